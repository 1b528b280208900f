# Simulated sensors. The real counterparts are a RealSense D415 and two GelSight Mini pads.
gelsight_mini:
  sensing_area_m: [0.0186, 0.0143]   # along the finger (pad x), across the finger (pad y)
  taxel_grid: [25, 20]               # rows along pad x, columns along pad y
  gel_thickness_m: 0.003             # deepest measurable penetration
  # TacSL-style compliance: rigid bodies interpenetrate the gel in proportion to force.
  contact_stiffness_n_m: 1200.0
  contact_damping_n_s_m: 20.0
  # The gel as a Winkler foundation: normal force = k_w x integral of depth over the contact area, one k_w for
  # every shape; contact_stiffness_n_m is only the nominal per-point value a new contact starts from
  # (sim_bridge/tactile.py adapts it so PyBullet's point springs follow the Winkler law).
  winkler_stiffness_n_m3: 1.8e+7
  friction: 1.0
  pad_names: [left, right]

d415:
  # A D415 depth profile at 30 fps (width, height, fps); intrinsics of that profile.
  profile: {width: 424, height: 240, fps: 30}
  intrinsics: {fx: 306.0, fy: 306.0, cx: 212.0, cy: 120.0}
  depth_range_m: [0.16, 3.0]
  # Stereo depth noise: sigma_z = z^2 * subpixel_rms_px / (fx * baseline_m); then mm quantization.
  noise:
    enabled: true
    subpixel_rms_px: 0.08
    baseline_m: 0.055
  # Fixed mount in the base frame: camera position and the point it looks at.
  mount:
    position_m: [1.05, 0.0, 0.62]
    look_at_m: [0.45, 0.0, 0.05]
  renderer: open3d_raycast           # open3d_raycast (fast, flat-shaded RGB) or pybullet_tiny (slow, textured)

world:
  table_size_m: [1.6, 1.2, 0.05]     # table top at z = 0 in the base frame
  table_center_xy_m: [0.45, 0.0]
  gravity_m_s2: 9.81
