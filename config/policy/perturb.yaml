# `vtdp policy eval --perturb`: robustness outside the training distribution (vtdp_ros/eval/perturbation.py).
# Scene: every placement range (x_m, y_m, yaw_rad of each object in config/tasks/<T>.yaml) and every size_scale
# range is widened about its centre by range_factor and moved by the shifts, so the eval draws poses and sizes the
# demos never saw (the JSON counts the values that fell outside the training ranges). Fixed geometry (the box,
# cabinet, cup and bowl specs) has no range and is not changed.
# Sensors: zero-mean Gaussian noise on what the policy observes (never on what the simulator does).
scene:
  range_factor: 1.5          # half-width x 1.5: e.g. OS block x 0.38..0.52 -> 0.345..0.555 m
  shift_x_m: 0.0             # added to every x_m range
  shift_y_m: 0.0             # added to every y_m range
  shift_yaw_rad: 0.0         # added to every yaw_rad range
  size_factor: 1.5           # size_scale half-width x 1.5: OS 0.85..1.1 -> 0.79..1.16 (5.8 cm < 8.5 cm opening)
noise:
  point_cloud_std_m: 0.002   # per point and coordinate, visual policy cloud (D415 depth noise is ~2 mm at 0.5 m)
  tactile_std_m: 0.0005      # per point and coordinate, tactile cloud (a sixth of the 3 mm gel depth)
  tcp_position_std_m: 0.001
  tcp_rotation_std_rad: 0.01 # a random rotation of this angle scale applied to the observed TCP orientation
  gripper_width_std_m: 0.0005
  pad_force_std_n: 0.05      # pad wrench forces (normal and shear)
  pad_torque_std_nm: 0.0005  # pad wrench torques
