"""Force-aware atomic skills: SAC training, evaluation, checkpoints, report (ROS-free core)."""
