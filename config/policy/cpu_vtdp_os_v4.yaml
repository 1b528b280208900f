# cpu_vtdp_os_v3.yaml with the gripper action as the absolute width target (gripper_action: target) instead of
# the step's change of it. The commanded width is the one integrated quantity the observation does not show: a
# delta policy that closes a little late or stops a little early cannot see it (the state has the measured width,
# which stops at the object). diffusion_policy found position targets far better than velocity commands; this
# applies it to the gripper only (the arm's deltas are integrated by the robot's own target pose). Every other
# setting is cpu_vtdp_os_v3.yaml's.
method: vtdp
horizon: 8
n_obs_steps: 2
n_pred_actions: 5
n_action_steps: 2
gripper_action: target      # the runner sends the delta that reaches it
encoder:
  point_mlp: [32, 64, 128]
  point_out: 64
  tactile_mlp: [32, 64, 128]
  tactile_out: 64
  state_mlp: [64]
  state_out: 64
  image_channels: [16, 32, 64]
  image_out: 64
  image_size: 96
  cloud_frame: tcp            # the policy read the block's place badly in the base frame (README, VT-DP)
transformer:
  n_emb: 128
  n_heads: 4
  n_cond_layers: 2
  n_layers: 2
  ffn_mult: 4
  dropout: 0.1
diffusion:
  num_train_timesteps: 100
  num_inference_steps: 10
  beta_schedule: squaredcos_cap_v2
  prediction_type: epsilon
  clip_sample: true
train:
  batch_size: 64
  lr: 3.0e-4
  weight_decay: 1.0e-3
  epochs: 70                   # ~160 steps an epoch on ~90 demos: ~11k steps, ~1 h at 3 steps/s
  warmup_steps: 200
  ema_decay: 0.995
  val_ratio: 0.1
  checkpoint_every_epochs: 1   # a partial run still evaluates
  val_every_epochs: 5
  seed: 0
  num_threads: 1               # 1 beats 2 on this shared 2-core machine (OpenMP threads wait on each other under load)
  max_steps_per_epoch: 0
