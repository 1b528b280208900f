# Safety limits in the command path (sim_robot_node; on hardware the same filter sits before the driver).
command:
  # Per control step the bound is speed / control_hz (20 Hz: 0.01 m, 0.05 rad, 0.005 m).
  max_linear_speed_m_s: 0.2
  max_angular_speed_rad_s: 1.0
  max_gripper_speed_m_s: 0.1
  # Real-time mode: no twist command for this long -> hold the pose (zero motion).
  stale_command_ms: 250
contact:
  # Per pad: above this normal force, motion of the pad into the contact (along its outward gel
  # normal) and further gripper closing are removed from the command.
  max_pad_normal_force_n: 20.0
workspace:
  # safety_node only (vtdp_ros/nodes/safety_node.py): the TCP must stay in this box in the base frame. A command
  # that would carry the TCP further out of it on an axis loses that axis' velocity component (motion back in and
  # along the box stays allowed). Generous: the table top is z = 0, the object region x 0.15..0.85.
  tcp_min_m: [0.0, -0.70, 0.0]
  tcp_max_m: [0.95, 0.70, 0.70]
sensors:
  # Consumers (twin_merger_node, policy, executor) flag an input stale after this long without data.
  stale_sensor_ms: 500
protective_stop:
  # Like a real UR5's protective stop, checked by the simulated cell every physics substep over every robot
  # link (sim_bridge/contacts.py): above either limit motion stops (the arm holds, the finger force stops
  # growing) and the episode / plan ends as protective_stop until the next reset.
  max_environment_force_n: 150.0     # robot links vs the table / fixed bodies (a UR5 stops near 150 N)
  max_hand_object_force_n: 40.0      # crush limit: robot links vs movable / articulated objects
  # 1: any single physics substep (4.2 ms) over a limit stops. Rigid-link contacts in PyBullet are impulsive
  # (a clamp-and-pull step of 4-9 N mean peaks at 48-66 N in one substep); N > 1 checks the mean of the
  # last N substeps instead (a real UR5 estimates force from filtered joint currents).
  window_substeps: 1
