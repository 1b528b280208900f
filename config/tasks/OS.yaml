# Object Stack: grasp a random block and stack it onto the platform. SI units; ranges are [low, high].
name: OS
instruction: "Grasp the block and stack it onto the platform"
max_steps: 400                    # 20 s at 20 Hz
block:
  size_m: [0.05, 0.05, 0.05]      # nominal edge lengths; scaled by size_scale ("a random block")
  size_scale: [0.85, 1.1]         # 4.25 .. 5.5 cm: always inside the 8.5 cm gripper opening
  mass_kg: [0.05, 0.18]           # wooden (~75 g for 5 cm) to dense plastic toy block
  friction: [0.5, 1.0]
  placement: {x_m: [0.38, 0.52], y_m: [-0.20, -0.08], yaw_rad: [-0.6, 0.6]}
  rgba: [0.85, 0.2, 0.2, 1.0]
platform:
  size_m: [0.12, 0.12, 0.04]
  friction: [0.5, 1.0]
  placement: {x_m: [0.40, 0.52], y_m: [0.08, 0.18], yaw_rad: [-0.3, 0.3]}
success:
  lift_height_m: 0.02             # 'block lifted': bottom 2 cm above the table, held by the gripper
  rest_speed_m_s: 0.02
  max_tilt_rad: 0.25
  inside_margin_m: 0.005          # block centre at least this far inside the platform edge
  z_tolerance_m: 0.008            # block bottom within 8 mm of the platform top
