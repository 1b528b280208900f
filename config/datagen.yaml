# VASK demonstration generation (vtdp datagen; vtdp_ros/datagen loads and checks it).
# Demos are recorded while the planned skills execute (one rosbag2/MCAP per episode), then filtered as in
# the paper: keep an episode only if the task succeeded AND its contact force was low.
version: 1
out_root: episodes                  # default output: <out_root>/<task>

filter:
  # Contact force = both pads' normal force over the contact periods only (a pad counts as in contact above
  # skill_training.yaml defaults.contact_threshold_n), over every recorded control step of the episode.
  # The force-penalised (F_p) skills run at 2.5-4.3 N mean per pad (p95 4.4-6 N); the Move policy trained
  # without F_p runs at 8.4 N. 5.0 N keeps every episode done at F_p force levels (the highest F_p mean,
  # 4.3 N, plus ~15% margin) and rejects squeezing executions at no-F_p levels.
  max_mean_contact_force_n: 5.0
  # Peak: the F_p p95 is 6 N; single-step peaks sit above it when an object is seated or a block is put
  # down (measured on OS/CP loopback runs: successful F_p episodes peak at ~6-10 N). 12 N (twice the F_p
  # p95) rejects hard impacts/squeezes while keeping ordinary seating transients.
  max_peak_contact_force_n: 12.0

recording:
  # The twin merger's settings (crop box, 256 visual + 128 tactile points) are read from this graph config's
  # twin_merger parameters, so the recorded policy clouds are the merge the policy sees in the lockstep graph.
  merger_graph: config/graphs/sim_lockstep.yaml
  # The full D415 cloud (~88k points, ~1.4 MB a message) every step would make a 300-step episode ~400 MB;
  # the merged policy clouds are recorded every step, the full cloud every N control steps (0 = never).
  camera_points_every_n_steps: 0
  # GelSight 32FC1 penetration depth images per pad and step (the pad clouds carry the same contact).
  tactile_depth_images: false
