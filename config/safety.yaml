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
sensors:
  # Consumers (twin_merger_node, policy, executor) flag an input stale after this long without data.
  stale_sensor_ms: 500
