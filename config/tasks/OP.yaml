# Open and Place: open a hinged box lid by its handle, then place the object inside the box.
name: OP
instruction: "Open the box and place the object inside"
max_steps: 600
box:
  geometry:                       # sim_bridge.objects.LidBoxSpec fields
    outer_size_m: [0.16, 0.18, 0.08]
    wall_m: 0.008
    lid_thickness_m: 0.008
    body_mass_kg: 0.8
    handle_size_m: [0.022, 0.022, 0.035]  # knob: 2.2 cm across the pinch (pads are 18.6 x 14.3 mm)
    handle_friction: 1.2                  # rubber-coated knob
    handle_inset_m: 0.025
    hinge_damping_nms: 0.05
    lid_max_rad: 2.0              # hinge stop ~115 deg: an opened lid rests against it
    fixed_base: true
    friction: 0.8
  lid_mass_kg: [0.07, 0.12]       # 5-8 mm wooden lid
  hinge_friction_nm: [0.03, 0.08] # with the lid's weight, lifting the knob takes ~0.6-1.3 N
  # Turned towards the robot a little: opening the lid tilts the wrist towards the lid's front, which must not
  # point radially away from the base (the UR wrist singularity, wrist 2 = 0).
  placement: {x_m: [0.42, 0.48], y_m: [-0.20, -0.15], yaw_rad: [0.15, 0.40]}
object:
  size_m: [0.04, 0.04, 0.05]
  size_scale: [0.9, 1.1]
  mass_kg: [0.05, 0.15]
  friction: [0.5, 1.0]
  placement: {x_m: [0.40, 0.50], y_m: [0.10, 0.20], yaw_rad: [-0.5, 0.5]}
  rgba: [0.9, 0.75, 0.1, 1.0]
success:
  lift_height_m: 0.02
  rest_speed_m_s: 0.02
  max_tilt_rad: 0.6               # inside the box it may lean on a wall
  inside_margin_m: 0.005
  lid_open_rad: 1.2               # 'lid open': ~70 deg, the opening is clear for a top-down place
