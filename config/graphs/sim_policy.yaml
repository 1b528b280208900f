# The lockstep sim graph with VT-DP in the loop (policy_node): deterministic closed-loop runs of a checkpoint.
# Launch: .venv/bin/python launch_scripts/sim_graph.py --config config/graphs/sim_policy.yaml \
#           --set policy.checkpoint=runs/vtdp_OS/latest.safetensors
# then reset the cell (sim_robot task/seed + /sim/reset): the policy acts once per observation set.
# `vtdp policy eval --via graph` uses this file's parameters (it runs the sim cell nodes itself, to judge
# success from the task's privileged state, and starts the other processes below).
name: sim_policy
ros_env:
  ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST
timing:
  startup_timeout_s: 60
  shutdown_grace_s: 5
  death_report_grace_s: 1.0
processes:
  - {name: sim_cell, node: sim_cell_node, required: true}
  - {name: twin_merger, node: twin_merger_node, required: true}
  - {name: policy, node: policy_node, required: true}
expect_groups: [sim_robot, sim_clock, sim_tactile, sim_camera, merger]
parameters:
  launcher: {require_messages: false}
  sim_robot: {mode: lockstep, safety_config: config/safety.yaml, task: "", seed: 0}
  # The policy observes once per control step, as the demos were recorded (vtdp_ros.datagen: every sensor read at
  # the end of each 20 Hz step): sensors sampled at the control rate in sim time are due exactly at each step's end.
  sim_tactile: {rate_hz: 20.0}
  sim_depth_camera: {rate_hz: 20.0, publish_images: false}
  twin_merger:                               # the settings of sim_lockstep.yaml (the demos' merge)
    use_sim_time: true
    latest_only: false
    tcp_by_stamp: true                       # crop each frame around the TCP of its own stamp (deterministic)
    crop_box_min_m: [0.15, -0.4, 0.012]
    crop_box_max_m: [0.85, 0.4, 0.45]
    gripper_radius_m: 0.12
    n_visual: 256
    n_tactile: 128
    prefilter_max_points: 4096
    voxel_m: 0.0
    nan_policy: drop
    safety_config: config/safety.yaml
    diagnostics_period_s: 0.5
  policy:
    use_sim_time: true
    checkpoint: ""                           # required: --set policy.checkpoint=PATH
    mode: lockstep
    control_hz: 20.0
    n_action_steps: 0                        # 0: the checkpoint's (2 of 5 predicted)
    stale_observation_ms: 5000.0             # lockstep: wall time an incomplete set may wait (a loaded machine: seconds)
    device: cpu
    threads: 1
    seed: 0
