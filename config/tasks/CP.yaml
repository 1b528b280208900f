# Cabinet and Place: pull the drawer open by its handle, then place the object inside the drawer.
name: CP
instruction: "Open the drawer and place the object inside"
max_steps: 600
cabinet:
  geometry:                       # sim_bridge.objects.CabinetSpec fields
    outer_size_m: [0.24, 0.28, 0.13]
    wall_m: 0.01
    drawer_height_m: 0.075
    drawer_clearance_m: 0.004
    cabinet_mass_kg: 6.0
    # pull stem: 6 cm out of the panel (real bar handles stand 30-60 mm off), 2 cm across the pinch (pads are
    # 18.6 x 14.3 mm): the rigid fingers (22 mm along it) clear the panel and the cap by 19 mm at a centred pinch
    handle_size_m: [0.06, 0.02, 0.02]
    handle_cap_size_m: [0.008, 0.036, 0.024]  # cap at the stem's end: a pinch on the stem hooks behind it
    handle_friction: 1.2
    slide_damping_ns_m: 8.0
    travel_m: 0.16
    fixed_base: true
    friction: 0.8
  slide_friction_n: [2.0, 4.0]    # Coulomb friction of the runners
  drawer_mass_kg: [0.4, 0.7]
  placement: {x_m: [0.60, 0.66], y_m: [0.10, 0.16], yaw_rad: [-0.12, 0.12]}
object:
  size_m: [0.04, 0.04, 0.05]
  size_scale: [0.9, 1.1]
  mass_kg: [0.05, 0.15]
  friction: [0.5, 1.0]
  placement: {x_m: [0.36, 0.46], y_m: [-0.22, -0.14], yaw_rad: [-0.5, 0.5]}  # clear of the pulled-out drawer
  rgba: [0.9, 0.75, 0.1, 1.0]
success:
  lift_height_m: 0.02
  rest_speed_m_s: 0.02
  max_tilt_rad: 0.6
  inside_margin_m: 0.005
  drawer_open_m: 0.10             # 'drawer open by 10 cm': room for the object in front of the carcass
