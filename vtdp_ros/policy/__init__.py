"""VT-DP: the visual-tactile diffusion policy (dataset, model, training, checkpoints)."""
