# VT-DP, paper-sized (vtdp_ros/policy/config.py validates every key). 13,266,471 parameters in all (the
# paper's 13.27 M; `vtdp bench policy --json` prints params_m): observation encoders 0.62 M, the transformer's
# observation encoder 11.06 M (14 layers, run once per prediction; its output and the decoder's cross-attention
# K/V are cached) and the noise-prediction decoder 1.59 M (1 layer, run at each of the 10 DDIM steps).
# Deep encoder, shallow decoder (as Kasai et al. 2021 for translation): at batch 1 a CPU is bound by reading
# weights, and the decoder's are read 10 times a prediction. The earlier 10 + 4 split (same total) ran at
# 11 Hz on this 2-core CPU, this one at 38 Hz (README, "Benchmark").
method: vtdp                 # vtdp | dp3 | rgb_tactile | rgb (oracle_demos = vtdp on reference demos)
horizon: 8
n_obs_steps: 2
n_pred_actions: 5            # the chunk from the current step on
n_action_steps: 2            # executed before the next prediction
# inference only (travels in the checkpoint): ACT's temporal ensembling, each step the mean over every kept
# prediction covering it, weight exp(-m*i), i = 0 the oldest; null = off. `vtdp policy set-inference` changes it.
temporal_ensemble: null
encoder:
  point_mlp: [64, 128, 512]  # DP3 per-point MLP (LayerNorm + ReLU), max-pool
  point_out: 256
  tactile_mlp: [64, 128, 512]
  tactile_out: 256
  state_mlp: [32]
  state_out: 256
  image_channels: [32, 64, 128]
  image_out: 256
  image_size: 96
transformer:
  n_emb: 256
  n_heads: 4
  n_cond_layers: 14
  n_layers: 1
  ffn_mult: 4
  dropout: 0.1
diffusion:
  num_train_timesteps: 100   # DDPM training
  num_inference_steps: 10    # DDIM inference
  beta_schedule: squaredcos_cap_v2
  prediction_type: epsilon
  clip_sample: true
train:
  batch_size: 128
  lr: 1.0e-4
  weight_decay: 1.0e-3
  epochs: 300
  warmup_steps: 500
  ema_decay: 0.995
  val_ratio: 0.1
  checkpoint_every_epochs: 20
  val_every_epochs: 5
  seed: 0
  num_threads: 2
  max_steps_per_epoch: 0
