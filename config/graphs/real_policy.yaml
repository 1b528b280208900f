# Digital-twin deployment of VT-DP on the real cell: the drivers (ours or the vendors', see real.yaml) run outside;
# this starts the twin merger (the twin arm replaces the real one in the D415 cloud), safety_node and policy_node.
# Launch: .venv/bin/python launch_scripts/real_graph.py --config config/graphs/real_policy.yaml \
#           --set policy.checkpoint=models/policy/vtdp_OS/policy_fp16.safetensors
# policy_node publishes on the command topics; safety_node gates them onto /vtdp/safety/*, the only command
# topics the drivers listen on. Calibrations: config/calibration/ (README: Running on the real robot).
name: real_policy
ros_env:
  ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST   # set SUBNET here if the drivers run on another host
timing:
  startup_timeout_s: 20
  shutdown_grace_s: 5
  death_report_grace_s: 1.0
processes:
  - {name: twin_merger, node: twin_merger_node, required: true}
  - {name: safety, node: safety_node, required: true}
  - {name: policy, node: policy_node, required: true}
# Drivers as in real.yaml (`--drivers ours|vendor`; vendor: started outside, as the replayed bag of
# tests/real/test_deploy.py). The GelSight pads run one gelsight_node each, named by a remap so that each reads its
# own parameters; add them to `ours.processes` once both lookup tables exist (`vtdp gelsight calibrate`):
#   - {name: gelsight_left, node: gelsight_node, required: true, args: [--ros-args, -r, "__node:=gelsight_left"]}
#   - {name: gelsight_right, node: gelsight_node, required: true, args: [--ros-args, -r, "__node:=gelsight_right"]}
# with parameters gelsight_left: {side: left, device: /dev/v4l/by-id/..., lut: config/calibration/gelsight_left_lut.npz}
drivers:
  default: ours
  ours:
    processes:
      - {name: ur_rtde, node: ur_rtde_node, required: true}
      - {name: realsense, node: realsense_node, required: true}
  vendor:
    processes: []
    remap: {}
driver_groups: [ur_driver, gripper, realsense, gelsight, pad_poses]
expect_groups: []
parameters:
  launcher: {require_messages: true}
  twin_merger:
    camera_calibration: config/calibration/camera.yaml   # `vtdp calibrate camera`
    twin: true                               # PyBullet twin arm replaces the real arm's points
    twin_arm_margin_m: 0.015
    tactile_alignment: config/calibration/tactile_alignment.yaml
    pad_pair_tolerance_ms: 10.0              # the two GelSights are stamped independently
    pad_pose_by_stamp: false                 # pad poses come from kinematics with their own stamps
    sensor_qos: best_effort                  # matches realsense-ros SENSOR_DATA and reliable writers (reliable: fewer drops)
    crop_box_min_m: [0.15, -0.4, 0.012]
    crop_box_max_m: [0.85, 0.4, 0.45]
    gripper_radius_m: 0.12
    n_visual: 256
    n_tactile: 128
    prefilter_max_points: 4096
    voxel_m: 0.005
    nan_policy: drop
    safety_config: config/safety.yaml
    diagnostics_period_s: 0.5
  safety: {safety_config: config/safety.yaml, diagnostics_period_s: 0.5}
  policy:
    checkpoint: ""                           # required: --set policy.checkpoint=PATH
    mode: realtime
    control_hz: 20.0                         # the demos' control rate
    observation_pairing: newest              # every driver stamps on its own: the newest of each part
    proprio_alignment: config/calibration/proprio_alignment.yaml   # `vtdp calibrate proprio`
    stale_observation_ms: 500.0              # any part older -> zero twist, gripper held, STALE on /diagnostics
    n_action_steps: 0
    device: cpu
    threads: 1
    seed: 0
