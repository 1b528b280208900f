# Training set-up of the force-aware atomic skills (SAC, stable-baselines3). SI units.
# Reward weights: see sim_bridge/skill_envs/rewards.py for the meaning of each term.
defaults:
  sac: {learning_rate: 0.0003, buffer_size: 100000, batch_size: 128, net_arch: [128, 128], gamma: 0.95,
        tau: 0.01, learning_starts: 1000, train_freq: 1, gradient_steps: 1, ent_coef: auto}
  total_steps: 50000
  checkpoint_every_steps: 10000
  eval_episodes: 100
  contact_threshold_n: 0.05          # a pad is "in contact" above this normal force
  reward:
    time_penalty: 0.02
    distance_scale_per_m: 8.0
    contact: 0.25
    force_free_n: 1.5                 # a gentle hold costs nothing; force above it does
    force_weight_per_n: 0.1
    force_limit_n: 6.0
    force_over_limit_weight_per_n: 0.3
    success: 10.0
    failure: 5.0
  randomization:
    object_mass_kg: [0.05, 0.25]
    object_friction: [0.6, 1.0]

skills:
  grasp:
    max_steps: 60
    action_axes: [ax, ay, az, arz, ac]
    target_lift_m: 0.05
    hold_steps: 4
    # H_r and C_r pay every step while the block is held; with gamma 0.95 holding just below the lift
    # target is worth up to (2.0 + 0.25) / 0.05 = 45, so the success bonus must exceed that, or the policy
    # learns to hover instead of finishing.
    # F_p is scaled up with the bonus so that squeezing harder than needed still costs a real share of it.
    reward: {premature_closure: 0.3, near_m: 0.015, height: 2.0, success: 50.0, force_weight_per_n: 0.3}
    randomization:
      object_size_m: [0.03, 0.05]
      object_xy_m: [[0.40, 0.50], [-0.06, 0.06]]
      object_yaw_rad: [-0.4, 0.4]
      start_offset_xy_m: [-0.03, 0.03]
      start_height_m: [0.06, 0.12]
  move:
    max_steps: 50
    action_axes: [ax, ay, az, ac]
    success_radius_m: 0.02
    hold_steps: 3
    randomization:
      object_size_m: [0.03, 0.05]
      initial_squeeze_m: [0.010, 0.020]
      goal_offset_xy_m: [-0.12, 0.12]
      goal_offset_z_m: [0.0, 0.10]
  rotate:
    max_steps: 50
    action_axes: [arx, ac]
    # Rotating loads the grip with torque; dropping the object must cost more than any force saved by
    # loosening the grip, or F_p teaches the policy to let go.
    reward: {failure: 20.0, success: 20.0}
    success_tolerance_rad: 0.1
    hold_steps: 3
    randomization:
      object_size_m: [0.03, 0.045]
      initial_squeeze_m: [0.012, 0.020]
      goal_angle_rad: [0.6, 1.6]
  lateral_move:
    max_steps: 50
    action_axes: [ax, ay, az, ac]
    success_radius_m: 0.015
    max_lift_m: 0.01
    hold_steps: 3
    randomization:
      object_size_m: [0.03, 0.05]
      initial_squeeze_m: [0.010, 0.020]
      goal_distance_m: [0.05, 0.12]
  horizontal_pull:
    max_steps: 50
    action_axes: [ax, ay, az, ac]
    success_tolerance_m: 0.015
    hold_steps: 3
    randomization:
      goal_opening_m: [0.08, 0.14]
      slide_friction_n: [2.0, 4.0]
      cabinet_x_m: [0.62, 0.68]
      cabinet_y_m: [-0.05, 0.05]
      start_offset_m: [-0.004, 0.004]
