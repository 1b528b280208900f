# `vtdp datagen --via graph`: VASK demonstrations recorded through the lockstep sim graph
# (vtdp_ros/datagen/graph.py). As sim_lockstep.yaml, plus the planner and the skill executor:
# the driver resets the cell and asks vlm_planner for a plan; skill_executor_node executes it with the
# trained skills (on the SIM ONLY privileged state that sim_robot publishes here), its commands go
# through sim_robot's safety filter, and its start/end events make recorder_node record the episode.
# The sensors sample once per control step (20 Hz, at the end of each step, stamped like the robot
# state), so the bag holds one observation per step, as the in-process recorder writes it.
name: sim_datagen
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
  - {name: vlm_planner, node: vlm_planner_node, required: true}
  - {name: skill_executor, node: skill_executor_node, required: true}
expect_groups: [sim_robot, sim_clock, sim_tactile, sim_camera, merger]
parameters:
  launcher: {require_messages: false}
  sim_robot: {mode: lockstep, safety_config: config/safety.yaml, task: "", seed: 0, publish_privileged: true}
  sim_tactile: {rate_hz: 20.0}                 # once per control step (240 Hz physics: every 12 steps)
  sim_depth_camera: {rate_hz: 20.0, publish_images: true}
  twin_merger:                                 # the in-process recorder's merger settings come from here too
    use_sim_time: true
    latest_only: false
    tcp_by_stamp: true                         # each camera frame cropped with the TCP pose of its own stamp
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
  recorder:
    use_sim_time: true
    out_dir: episodes                          # the driver sets the run's --out
    end_grace_s: 3.5
    # the in-process bag's topics (vtdp_ros.datagen.recording.recorded_topics with the default config); the
    # recorder keeps /vtdp/episode_events out of the bag (it acts on them)
    topics: [joint_states, gripper_state, tcp_pose, ft_wrench, twist_cmd, gripper_cmd, policy_visual, policy_tactile,
             camera_extrinsics, skill_plan, skill_status,
             gelsight_left_points, gelsight_left_contact, gelsight_left_pose,
             gelsight_right_points, gelsight_right_contact, gelsight_right_pose]
  # lockstep: nothing moves while the planner waits, so waiting longer for the first colour frame loses nothing;
  # at 10 s a loaded machine (the test suite's two workers) lost the first episode ("no camera image ... within 10 s")
  vlm_planner: {planner: "", image_timeout_s: 30.0}
  # replan: false here; `vtdp datagen --via graph` sets it from --replan/--no-replan (default on, replanning
  # through vlm_planner, transitions.max_replans, as the in-process path replans through its own backend)
  skill_executor: {models_dir: "", executor_config: "", step_timeout_s: 30.0, replan: false}
