# The real cell: the drivers (ours or the vendors', `drivers` below), safety node, twin merger, recorder and
# planner; the launcher checks that every driver topic is alive (README "Running on the real robot").
name: real
ros_env:
  ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST   # set SUBNET here if the drivers run on another host
timing:
  startup_timeout_s: 20
  shutdown_grace_s: 5
  death_report_grace_s: 1.0
processes:
  - {name: twin_merger, node: twin_merger_node, required: true}
  - {name: recorder, node: recorder_node, required: true}
  # every command (executor, policy, teleop) goes through safety_node: the drivers (ur_rtde_node, gripper_node)
  # listen only on its output, /vtdp/safety/{twist_cmd,gripper_cmd}
  - {name: safety, node: safety_node, required: true}
  # VASK planner: idle until a request on /vask/task_request; endpoint from config/vask.yaml
  - {name: vlm_planner, node: vlm_planner_node, required: false}
# Drivers, `launch_scripts/real_graph.py --drivers ours|vendor` (vtdp_ros/graph/drivers.py). Both publish the
# same topics (msgs_py/topics.py uses the vendors' names and frames), so only the drivers' processes change:
#   ours:   ur_rtde_node (RTDE speedL at 125 Hz: the primary command path) and realsense_node (pyrealsense2);
#   vendor: Universal_Robots_ROS2_Driver + MoveIt Servo and realsense-ros, started outside. Servo must read
#           safety_node's output (cartesian_command_in_topic: /vtdp/safety/twist_cmd), never
#           /servo_node/delta_twist_cmds (the unfiltered command topic every command source publishes on).
# The gripper, the GelSight pads and the pad kinematics are ours in both modes (the wheels lack the vendors'
# control_msgs / ur_msgs). `remap`: per process {from: to}, for a vendor launched under other names.
drivers:
  default: ours
  ours:
    processes:
      - {name: ur_rtde, node: ur_rtde_node, required: true}
      - {name: realsense, node: realsense_node, required: true}
  vendor:
    processes: []
    remap: {}          # e.g. twin_merger: {/joint_states: /ur5/joint_states} for a namespaced UR driver
# pad_poses: pad frames in base, from a kinematics publisher (FK of /joint_states + gripper width)
driver_groups: [ur_driver, gripper, realsense, gelsight, pad_poses]
expect_groups: []
parameters:
  launcher: {require_messages: true}
  twin_merger:
    # the D415 depth optical frame in base (`vtdp calibrate camera`; the committed file is the sim's nominal mount)
    camera_calibration: config/calibration/camera.yaml
    twin: true                               # PyBullet twin of the UR5 follows /joint_states; its arm replaces the real
    twin_arm_margin_m: 0.015                 # real points this close to the twin arm are dropped
    tactile_alignment: config/calibration/tactile_alignment.yaml   # real GelSight clouds -> the sim pads'
    pad_pair_tolerance_ms: 10.0              # two USB GelSights are stamped independently (a few ms apart)
    sensor_qos: best_effort                  # matches realsense-ros SENSOR_DATA and reliable writers (reliable: fewer drops)
    crop_box_min_m: [0.15, -0.4, 0.012]
    crop_box_max_m: [0.85, 0.4, 0.45]
    gripper_radius_m: 0.12
    n_visual: 256
    n_tactile: 128
    pad_pose_by_stamp: false                 # pad poses come from kinematics with their own stamps
    prefilter_max_points: 4096
    voxel_m: 0.005
    nan_policy: drop
    safety_config: config/safety.yaml
    diagnostics_period_s: 0.5
  safety: {safety_config: config/safety.yaml, diagnostics_period_s: 0.5}
  recorder:
    out_dir: episodes
    end_grace_s: 0.5
    topics: [group:sim_robot, group:sim_tactile, group:sim_camera, group:merger, group:commands]
  vlm_planner:
    image_timeout_s: 2.0                     # newest colour frame at most this old (else wait this long)
