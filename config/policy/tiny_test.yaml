# A tiny VT-DP for tests and pipeline smoke runs (`vtdp pipeline ... --config config/policy/tiny_test.yaml`):
# same structure as vtdp.yaml, a few thousand parameters; it trains in seconds and learns nothing useful.
method: vtdp
horizon: 8
n_obs_steps: 2
n_pred_actions: 5
n_action_steps: 2
encoder:
  point_mlp: [16, 32]
  point_out: 16
  tactile_mlp: [16, 32]
  tactile_out: 16
  state_mlp: [16]
  state_out: 16
  image_channels: [8, 16]
  image_out: 16
  image_size: 32
transformer:
  n_emb: 32
  n_heads: 2
  n_cond_layers: 1
  n_layers: 1
  ffn_mult: 2
  dropout: 0.0
diffusion:
  num_train_timesteps: 100
  num_inference_steps: 10
  beta_schedule: squaredcos_cap_v2
  prediction_type: epsilon
  clip_sample: true
train:
  batch_size: 16
  lr: 1.0e-3
  weight_decay: 1.0e-3
  epochs: 1
  warmup_steps: 5
  ema_decay: 0.995
  val_ratio: 0.1
  checkpoint_every_epochs: 1
  val_every_epochs: 1
  seed: 0
  num_threads: 1
  max_steps_per_epoch: 4       # a smoke run: at most 4 optimizer steps an epoch
