# The simulated cell in real-time mode (hardware-like pacing, stamps from the wall clock).
# Launch: .venv/bin/python launch_scripts/sim_graph.py
name: sim
ros_env:
  ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST   # loopback-only discovery; never multicast off-host
timing:
  startup_timeout_s: 60
  shutdown_grace_s: 5
  death_report_grace_s: 3.0                  # after a required node dies, let watchdogs report first (stale
                                             # after 0.5 s, diagnostics every 0.5 s: 1.5 s was missed at load)
processes:
  # sim_robot listens on safety_node's output only (as ur_rtde_node does on hardware); command sources keep
  # publishing /servo_node/delta_twist_cmds and /gripper/command. sim_robot keeps its own filter (same core).
  - name: sim_cell
    node: sim_cell_node
    required: true
    args: [--ros-args, -r, "/servo_node/delta_twist_cmds:=/vtdp/safety/twist_cmd",
           -r, "/gripper/command:=/vtdp/safety/gripper_cmd"]
  - {name: safety, node: safety_node, required: true}
  - {name: twin_merger, node: twin_merger_node, required: true}
  # VASK planner: idle until a request on /vask/task_request; endpoint from config/vask.yaml
  - {name: vlm_planner, node: vlm_planner_node, required: false}
expect_groups: [sim_robot, sim_tactile, sim_camera, merger]
parameters:
  launcher: {require_messages: true}
  sim_robot: {mode: realtime, safety_config: config/safety.yaml, task: "", seed: 0}
  safety: {safety_config: config/safety.yaml, diagnostics_period_s: 0.5}
  sim_tactile: {rate_hz: 25.0}               # GelSight Mini frame rate
  sim_depth_camera: {rate_hz: 30.0, publish_images: true}
  twin_merger: &merger
    crop_box_min_m: [0.15, -0.4, 0.012]      # object region: above the table top (z = 0) in front of the robot
    crop_box_max_m: [0.85, 0.4, 0.45]
    gripper_radius_m: 0.12                   # plus everything within this of the TCP
    n_visual: 256
    n_tactile: 128
    prefilter_max_points: 4096               # random pre-filter before farthest point sampling
    voxel_m: 0.0
    nan_policy: drop                         # non-finite points dropped; a cloud claiming is_dense with NaN is rejected
    safety_config: config/safety.yaml
    diagnostics_period_s: 0.5
  vlm_planner:
    image_timeout_s: 2.0                     # newest colour frame at most this old (else wait this long)
