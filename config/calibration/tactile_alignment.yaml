# real GelSight Mini pads -> the simulated pads (twin_merger parameter tactile_alignment). Per pad: the measured
# depth d' = depth_scale * d + depth_offset_m (taxels with d' <= 0 leave the cloud), then the real pad frame ->
# sim pad frame transform (position_m, quat_xyzw), e.g. a sensor mounted turned by 180 degrees about its normal.
# The identity below until the pads are compared with the simulation (README: Running on the real robot).
tactile:
  left: {depth_scale: 1.0, depth_offset_m: 0.0, position_m: [0.0, 0.0, 0.0], quat_xyzw: [0.0, 0.0, 0.0, 1.0]}
  right: {depth_scale: 1.0, depth_offset_m: 0.0, position_m: [0.0, 0.0, 0.0], quat_xyzw: [0.0, 0.0, 0.0, 1.0]}
