# cpu_vtdp_os_v3.yaml (TCP-frame clouds) for the OP demos: 52 kept episodes, 17k steps, ~267 steps an epoch at
# batch 64, so 50 epochs give ~13k steps (more than the OS run's 70 epochs, ~10k). Every other setting as cpu_vtdp_os_v3.yaml.
method: vtdp
horizon: 8
n_obs_steps: 2
n_pred_actions: 5
n_action_steps: 2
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
  epochs: 50                   # ~13k steps on the 52 OP demos, ~1.2 h at 3 steps/s
  warmup_steps: 200
  ema_decay: 0.995
  val_ratio: 0.1
  checkpoint_every_epochs: 1   # a partial run still evaluates
  val_every_epochs: 5
  seed: 0
  num_threads: 1               # 1 beats 2 on this shared 2-core machine (OpenMP threads wait on each other under load)
  max_steps_per_epoch: 0
