# T_base_camera: the D415 depth optical frame in base (twin_merger parameter camera_calibration).
# NOMINAL: the simulated mount of config/sensors.yaml (position + look-at point), not a measurement. On the real
# cell replace it with `vtdp calibrate camera --points pairs.yaml` (README: Running on the real robot).
frame: camera_depth_optical_frame in base
position_m:
- 1.05
- 0.0
- 0.62
quat_xyzw:
- 0.64975947
- 0.64975947
- -0.27894916
- -0.27894916
rms_residual_m: 0.0
pairs: 0
