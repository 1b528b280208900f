# UR5 (CB3) + parallel gripper with two GelSight Mini pads. SI units throughout.
ur5:
  # CB3 DH table (standard DH): d1, a2, a3, d4, d5, d6 from Universal Robots.
  dh_d_m: [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823]
  dh_a_m: [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0]
  dh_alpha_rad: [1.5707963267948966, 0.0, 0.0, 1.5707963267948966, -1.5707963267948966, 0.0]
  joint_names: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
  joint_lower_rad: [-6.283185, -6.283185, -3.141593, -6.283185, -6.283185, -6.283185]
  joint_upper_rad: [6.283185, 6.283185, 3.141593, 6.283185, 6.283185, 6.283185]
  joint_velocity_limit_rad_s: 3.141593   # 180 deg/s, UR5 CB3 spec
  joint_max_torque_nm: [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]
  # Home: TCP at (0.45, 0, 0.25) m in base, gripper pointing straight down, fingers opening along y.
  home_joint_positions_rad: [2.896614, -1.687011, 1.761017, -1.644802, -1.570796, -1.815775]
  # The UR "base" frame (DH base, what tcp_pose_broadcaster reports) is the simulation's world frame;
  # base_link is rotated by pi about z from it (as in ur_description).

gripper:
  tcp_offset_from_tool0_m: 0.150     # tool0 -> TCP (between the two gel surfaces' centres), along tool0 z
  width_min_m: 0.0
  width_max_m: 0.085
  max_grip_force_n: 25.0             # finger drive force limit per finger
  finger_stiffness_n_m: 600.0        # compliant drive: grip force ~ stiffness x (object width - commanded width) / 2
  finger_damping_n_s_m: 8.0
  finger_speed_m_s: 0.10
  finger_mass_kg: 0.05

control:
  physics_hz: 240
  control_hz: 20
  # Per control step bounds of the 7-D relative TCP command {ax, ay, az, arx, ary, arz, ac}.
  max_translation_m: 0.01
  max_rotation_rad: 0.05
  max_gripper_delta_m: 0.005
  ik_iterations: 8
  ik_damping: 0.01
  reanchor_error_m: 0.02             # commanded pose re-anchors to the measured one when blocked beyond this
