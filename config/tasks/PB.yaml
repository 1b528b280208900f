# Pour Ball: grasp a cup holding a small ball, move it above the bowl, tilt it to pour the ball in.
name: PB
instruction: "Pour the ball from the cup into the bowl"
max_steps: 500
cup:
  geometry:                       # sim_bridge.objects.CupSpec fields
    inner_radius_m: 0.026         # 6 cm outer diameter: flat faces at +-y for the pinch
    wall_m: 0.004
    height_m: 0.08
    segments: 12
    ball_radius_m: 0.012
    ball_friction: 0.4
  mass_kg: [0.06, 0.12]           # paper cup .. light plastic cup
  friction: [0.5, 1.0]
  ball_mass_kg: [0.005, 0.02]     # ping-pong .. rubber ball
  placement: {x_m: [0.40, 0.50], y_m: [-0.18, -0.08], yaw_rad: [-3.14159, 3.14159]}
bowl:
  geometry:                       # sim_bridge.objects.BowlSpec fields
    inner_radius_m: 0.075
    wall_m: 0.006
    height_m: 0.05
    mass_kg: 0.35
    segments: 16
    friction: 0.8
    fixed_base: false
  placement: {x_m: [0.42, 0.52], y_m: [0.08, 0.16], yaw_rad: [0.0, 0.0]}
success:
  lift_height_m: 0.02
  above_bowl_clearance_m: 0.01    # 'cup above bowl': cup bottom 1 cm above the rim ...
  above_bowl_radius_m: 0.06       # ... and its axis within 6 cm of the bowl centre
  ball_rest_speed_m_s: 0.05       # 'ball in bowl': inside the bowl, out of the cup, nearly still
