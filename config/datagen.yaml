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
  # Peak (largest single-step pad normal force): the F_p p95 is 4.4-6 N; single-step peaks sit above it when an
  # object is seated or put down. Measured (vtdp datagen --loopback, 10 episodes each): successful OS/CP
  # episodes peak at 4.9-8.2 N. 10 N (~1.7x the F_p p95) keeps those and rejects hard squeezes / impacts.
  max_peak_contact_force_n: 10.0
  # Whole hand (every robot link vs the task objects, sim_bridge/contacts.py; both pads summed plus the
  # fingers / gripper body): mean over the control steps with hand-object contact, and the largest substep.
  # Initial values, not yet measured on retrained skills: 2 pads x the 5 N pad limit + 2 N for shear and
  # unsensed force; the peak at the protective stop's 40 N crush limit. null: off.
  max_mean_hand_force_n: 12.0
  max_peak_hand_force_n: 40.0

recording:
  # The twin merger's settings (crop box, 256 visual + 128 tactile points) are read from this graph config's
  # twin_merger parameters, so the recorded policy clouds are the merge the policy sees in the lockstep graph.
  merger_graph: config/graphs/sim_lockstep.yaml
  # The merged policy clouds are recorded every step; the full D415 cloud (~88k points x,y,z,rgb, 1.4 MB a
  # message) every N control steps (0 = never). Measured on a 130-step OS episode: N=0 1.8 MB, 6.8 s;
  # N=20 (1 Hz) 12 MB, 7.7 s; N=1 177 MB, 9.8 s. The policy needs only the merged clouds: default off.
  camera_points_every_n_steps: 0
  # GelSight 32FC1 penetration depth images per pad and step (the pad clouds carry the same contact).
  tactile_depth_images: false
  # The D415 colour frame area-resized to N x N rgb8 on /vtdp/policy/rgb every step, for the RGB policy variants
  # (vtdp dataset build stores it as data/img). 0 = off. Cost: see the README's VT-DP section.
  policy_rgb_size_px: 0
