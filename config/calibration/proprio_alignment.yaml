# real -> sim proprioception, per state dimension: sim = scale * real + offset (`vtdp calibrate proprio`).
# The identity until fitted from paired real/sim samples (README: Running on the real robot).
proprio:
  tcp_x_m:
    scale: 1.0
    offset: 0.0
  tcp_y_m:
    scale: 1.0
    offset: 0.0
  tcp_z_m:
    scale: 1.0
    offset: 0.0
  tcp_r00:
    scale: 1.0
    offset: 0.0
  tcp_r10:
    scale: 1.0
    offset: 0.0
  tcp_r20:
    scale: 1.0
    offset: 0.0
  tcp_r01:
    scale: 1.0
    offset: 0.0
  tcp_r11:
    scale: 1.0
    offset: 0.0
  tcp_r21:
    scale: 1.0
    offset: 0.0
  gripper_width_m:
    scale: 1.0
    offset: 0.0
  left_fx_n:
    scale: 1.0
    offset: 0.0
  left_fy_n:
    scale: 1.0
    offset: 0.0
  left_fz_n:
    scale: 1.0
    offset: 0.0
  left_tx_nm:
    scale: 1.0
    offset: 0.0
  left_ty_nm:
    scale: 1.0
    offset: 0.0
  left_tz_nm:
    scale: 1.0
    offset: 0.0
  right_fx_n:
    scale: 1.0
    offset: 0.0
  right_fy_n:
    scale: 1.0
    offset: 0.0
  right_fz_n:
    scale: 1.0
    offset: 0.0
  right_tx_nm:
    scale: 1.0
    offset: 0.0
  right_ty_nm:
    scale: 1.0
    offset: 0.0
  right_tz_nm:
    scale: 1.0
    offset: 0.0
