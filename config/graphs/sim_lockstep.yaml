# The simulated cell in lockstep mode: one control step per TwistStamped command, stamps in sim
# time, every consumer on use_sim_time; with the episode recorder. For data generation and eval.
name: sim_lockstep
ros_env:
  ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST
timing:
  startup_timeout_s: 60
  shutdown_grace_s: 5
  death_report_grace_s: 1.0
processes:
  - {name: sim_cell, node: sim_cell_node, required: true}
  - {name: twin_merger, node: twin_merger_node, required: true}
  - {name: recorder, node: recorder_node, required: true}
expect_groups: [sim_robot, sim_clock, sim_tactile, sim_camera, merger]
parameters:
  launcher: {require_messages: false}        # nothing flows until the first command: publishers suffice
  sim_robot: {mode: lockstep, safety_config: config/safety.yaml, task: "", seed: 0}
  # sensors sample at their own rates in sim time, inside each control step (240 Hz physics:
  # camera every 8 physics steps = 30 Hz; pads every 10 = 24 Hz for a declared 25 Hz)
  sim_tactile: {rate_hz: 25.0}
  sim_depth_camera: {rate_hz: 30.0, publish_images: true}
  twin_merger:
    use_sim_time: true
    latest_only: false                       # process every camera frame: recorded outputs are deterministic
    crop_box_min_m: [0.15, -0.4, 0.012]     # 12 mm: above the D415 depth noise on the table (~1 mm at 0.5 m); at 5 mm ~220 of the 256 policy points were table noise
    crop_box_max_m: [0.85, 0.4, 0.45]
    gripper_radius_m: 0.12
    n_visual: 256
    n_tactile: 128
    prefilter_max_points: 4096
    voxel_m: 0.0
    nan_policy: drop
    safety_config: config/safety.yaml
    diagnostics_period_s: 0.5
  recorder:
    use_sim_time: true
    out_dir: episodes
    # close once no episode message arrived for this long; >= Fast DDS's reliable heartbeat period
    # (3 s), so samples lost at the very end of an episode (nothing follows them in lockstep to reveal
    # the gap) are repaired before the bag closes
    end_grace_s: 3.5
    topics: [group:sim_robot, group:sim_clock, group:sim_tactile, group:sim_camera, group:merger, group:commands, skill_plan, skill_status]
