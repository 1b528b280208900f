# Training set-up of the force-aware atomic skills (SAC, stable-baselines3). SI units.
# Reward weights: see sim_bridge/skill_envs/rewards.py for the meaning of each term.
defaults:
  sac: {learning_rate: 0.0003, buffer_size: 100000, batch_size: 128, net_arch: [128, 128], gamma: 0.95,
        tau: 0.01, learning_starts: 1000, train_freq: 1, gradient_steps: 1, ent_coef: auto,
        target_entropy: auto}   # SB3's default (-action dims); a skill may set a lower one (README, Grasp cup family)
  total_steps: 50000
  checkpoint_every_steps: 10000
  eval_episodes: 100
  contact_threshold_n: 0.05          # a pad is "in contact" above this normal force
  reward:
    time_penalty: 0.02
    distance_scale_per_m: 8.0
    contact: 0.25
    force_free_n: 1.5                 # a gentle hold costs nothing; force above it does
    force_weight_per_n: 0.1
    force_limit_n: 6.0
    force_over_limit_weight_per_n: 0.3
    force_penalty_max_per_step: 10.0  # F_p per step is bounded: impacts are the protective stop's job (base.py)
    # F_p is charged on the whole-hand force (rewards.whole_hand_force_n): per-pad mean pad force, plus the
    # unsensed hand-object force (fingers, gripper body, wrist) and the force against the table / fixed bodies,
    # each weighted per newton. unsensed >= 1: a newton through a finger costs at least as much as one
    # through the pads (1 / n_pads each), so pushing with the fingers cannot lower the penalty.
    unsensed_force_weight: 1.5
    environment_force_weight: 1.0
    protective_stop: 10.0             # on top of `failure` when the protective stop ends the episode
    success: 10.0
    failure: 5.0
  randomization:
    object_mass_kg: [0.05, 0.25]
    object_friction: [0.6, 1.0]

skills:
  grasp:
    max_steps: 80                     # learned reach: 10-20 cm at <= 1 cm/step, then close, lift 5 cm, hold
    action_axes: [ax, ay, az, arz, ac]
    target_lift_m: 0.05
    hold_steps: 4
    # H_r and C_r pay every step while the block is held; with gamma 0.95 holding just below the lift
    # target is worth up to (2.0 + 0.25) / 0.05 = 45, so the success bonus must exceed that, or the policy
    # learns to hover instead of finishing.
    # F_p is scaled up with the bonus so that squeezing harder than needed still costs a real share of it.
    # With a 10-20 cm learned reach every step far from the block costs ~1 (time + tanh distance), so with gamma
    # 0.95 the rest of an episode is worth down to -20: a failure ending cheaper than that (knocking the block
    # away, a protective stop) is a way out the policy learns to take (measured: the first 44k-step run flew
    # off and slammed the table). failure (+ protective_stop) must cost more than -20.
    reward: {premature_closure: 0.3, near_m: 0.015, height: 2.0, success: 50.0, force_weight_per_n: 0.3,
             failure: 25.0, protective_stop: 10.0}
    # SAC from demonstrations: the replay buffer starts with this many episodes of the scripted privileged
    # solver (sim_bridge/skill_envs/oracles.py, 30 of 30 successful); without them 0 successes in ~60k steps.
    demo_episodes: 60
    demo_batch_fraction: 0.5          # half of every SAC batch from the demos (as RLPD); 0 = one shared buffer
    # Skills v2 coverage: blocks and the OP lid knob (one-hot family in the observation; the knob's success is a
    # gentle still pinch, families.py). Without the BC term in the actor updates the knob was never pinched
    # (block 0.81, knob 0.00 in 100 eval episodes); with it 0.99 (block 1.00, knob 0.98). The cup family is
    # off: every run with it diverged (critic loss 1e8+, README "Skill coverage").
    family_weight_block: 1.0
    family_weight_knob: 1.0
    # The drawer handle's stem (CP's cabinet) has a policy of its own, a family expert (README "Family experts"):
    # `vtdp skills train --skill grasp --family handle`, experts/handle/, 50k SAC steps per variant. No plan grasps
    # the handle (Horizontal pull reaches and clamps it itself), so it extends Grasp's coverage without changing a
    # task.
    family_weight_handle: 1.0
    family_experts: [handle]
    # Family expert (opt-in, off: README "Family experts"): the cup (PB) with a policy of its own, trained on cups
    # alone beside the block + knob one (`vtdp skills train --skill grasp --family cup`, committed in
    # experts/cup/): with the three families in one network SAC diverged (automatic temperature) or learned the
    # cup and lost the knob (README "Skill coverage"). The library routes each episode by the family one-hot both
    # policies observe. Off because PB's Move and Rotate were fitted to the block Grasp's cup hand-overs (PB
    # 0.55 -> 0.00 with it on). Switched on in a VTDP_CONFIG_DIR copy by `python -m
    # vtdp_ros.skills.family_experts --out DIR` (these keys, and Move's below):
    # family_weight_cup: 1.0
    # family_experts: [handle, cup]
    bc_weight: 10.0
    # Before SAC: the actor clones the demos (alone: 8 of 10 eval episodes), the critics evaluate it on them.
    bc_pretrain_steps: 3000
    critic_pretrain_steps: 3000
    start_clearance_m: 0.02           # start poses with the hand within 2 cm of the block are drawn again
    randomization:
      object_size_m: [0.03, 0.056]   # covers the task objects: OS block 4.25-5.5 cm, OP/CP object 3.6-4.4 cm
      object_xy_m: [[0.40, 0.50], [-0.06, 0.06]]
      object_yaw_rad: [-0.4, 0.4]
      # Learned reach (paper: -tanh(D_e) does the approach): TCP start 10-20 cm from the block centre.
      start_distance_m: [0.10, 0.20]
      start_elevation_rad: [0.6, 1.5708]   # above the horizontal: the tips start clear of the table
      start_azimuth_rad: [-3.1416, 3.1416]
  move:
    max_steps: 50
    action_axes: [ax, ay, az, ac]
    success_radius_m: 0.02
    hold_steps: 3
    # Goal error, held offset, velocity and the tool x axis observed in the frame turned by the TCP's yaw
    # (holding.MoveEnv._yaw_frame): the command acts in the tool frame, and a Grasp hands over at -0.45..0.56 rad
    # of yaw (OS), where a base-frame Move trained at yaw 0 steered wrong. At yaw 0 (every training start) the
    # observation is the base-frame one, so the committed checkpoints were kept (100 env episodes, F_p: 0.98 with
    # it, 0.99 without; the yaw drifts slightly in an episode).
    yaw_frame_observation: 1
    # Family expert (opt-in, off as Grasp's): a cup carried with its ball (PB) with a policy of its own, beside the
    # committed block Move, which predates families (trained block-only: base_observes_family 0, it is served its
    # observation without the one-hot). `vtdp skills train --skill move --family cup` trains it from MoveOracle
    # demos with BC (the Grasp / Rotate / open_lid recipe; expert_settings are its own keys), committed in
    # experts/cup/. Switched on with Grasp's (python -m vtdp_ros.skills.family_experts):
    # family_weight_block: 1.0
    # family_weight_cup: 1.0
    # family_experts: [cup]
    # base_observes_family: 0
    # expert_settings:
    #   cup: {demo_episodes: 50, demo_batch_fraction: 0.5, bc_pretrain_steps: 3000, critic_pretrain_steps: 3000,
    #         bc_weight: 10.0}
    # The committed Move predates Skills v2 (50k SAC steps, no demos). A retrain from 50 MoveOracle demos
    # (demo_episodes / demo_batch_fraction / bc_pretrain_steps as grasp) with a 4-20 mm set-up squeeze reached
    # 0.91 in 100 env episodes but 0.30 of its plan steps in OS (runs/skills_v10): not committed.
    randomization:
      object_size_m: [0.03, 0.056]   # covers the task objects: OS block 4.25-5.5 cm, OP/CP object 3.6-4.4 cm
      initial_squeeze_m: [0.010, 0.020]
      goal_offset_xy_m: [-0.12, 0.12]
      goal_offset_z_m: [0.0, 0.10]
  rotate:
    max_steps: 70                     # a light hand-over grip is tightened first (the solver: 43-47 steps)
    # About the pinch axis (tool y, through both pads), as the scripted PB reference pours: about tool x the cup
    # tips towards a pad and the ball lands on the gripper. PB pours at -1.8 rad and turns back by +1.8.
    action_axes: [ary, ac]
    # Rotating loads the grip with torque; dropping the object must cost more than any force saved by
    # loosening the grip, or F_p teaches the policy to let go.
    reward: {failure: 20.0, success: 20.0}
    success_tolerance_rad: 0.1
    hold_steps: 3
    # Skills v2 coverage: the held block or the PB cup with its ball (one-hot family in the observation), goal
    # angles of both signs up to a pour, lifted 12 cm first so that a pour-angle turn keeps wrist_2_link above
    # the table (set-up starts). SAC from 50 RotateOracle demos with BC + critic pretraining and a BC term in the
    # actor updates (the open_lid recipe). README "A pour (PB)" has the runs and figures.
    family_weight_block: 1.0
    family_weight_cup: 2.0
    lift_before_start_m: 0.12
    # 3 of 4 cup starts are hand-overs recorded in PB (the committed Grasp and Move, executor.yaml as committed):
    # `vtdp skills handovers --task PB --episodes 150 --seed 5000 --out config/handovers/PB_rotate.json
    # --planner keyword`. Every hand-made set-up missed them (lighter, lower, elsewhere, fingers less far in).
    start_bank: config/handovers/PB_rotate.json
    start_bank_share: 0.75
    gripper_close_only: 1             # may tighten a light grip, never open it (opening dropped the cup)
    cup_max_slide_m: 0.015
    tilt_observation: 1               # the grip's tilt from top-down: a tilted start turns back upright
    start_tilt_fraction: 0.5
    demo_episodes: 50
    demo_batch_fraction: 0.5
    bc_pretrain_steps: 3000
    critic_pretrain_steps: 3000
    bc_weight: 10.0
    randomization:
      object_size_m: [0.03, 0.045]
      initial_squeeze_m: [0.012, 0.020]
      # positive turns past 1.2 rad swing the wrist into the table about the pinch axis
      goal_angle_ranges_rad: [[-1.8, -0.6], [0.6, 1.2]]
      start_tilt_ranges_rad: [[-1.8, -0.6], [0.6, 1.2]]
      cup_grip_n: [2.5, 6.0]          # set-up cup starts: light grips as handed over (the solver tightens them)
      cup_xy_m: [[0.38, 0.52], [-0.15, 0.15]]
      cup_lift_m: [0.10, 0.13]
  lateral_move:
    max_steps: 50
    action_axes: [ax, ay, az, ac]
    success_radius_m: 0.015
    max_lift_m: 0.01
    hold_steps: 3
    # The pre-v2 F_p policy lost 9-11 of 100 episodes to the protective stop: it lifted, opened the gripper and
    # drove down at 1 cm/step, a fingertip into the table (670-1590 N); its start had the tips 0-10 mm above the
    # table. The F_p retrain (60k SAC steps) starts with the block held 5-12 mm below the pads' centre (the tips
    # that much higher) and a stop costs 25 on top of the failure (was 10).
    reward: {protective_stop: 25.0}
    randomization:
      object_size_m: [0.03, 0.056]   # covers the task objects: OS block 4.25-5.5 cm, OP/CP object 3.6-4.4 cm
      initial_squeeze_m: [0.010, 0.020]
      hold_offset_z_m: [0.005, 0.012]
      goal_distance_m: [0.05, 0.12]
  horizontal_pull:
    # learned reach of 10-20 cm, clamp, pull 8-14 cm, hold. The gel pinch creeps along the stem when pulled
    # faster than ~3 mm/step and the rigid finger then meets the cap (> 40 N): the scripted solver needed
    # 118-172 steps (8 seeds) at 0.5-1.4 mm/step on the 36 mm stem (125-161 on the 60 mm stem with the slow
    # zone below), so 70 steps could not be solved gently.
    # 260: the pull itself takes ~60-100 steps at <= 3 mm/step after a 40-50 step reach and pinch; at 200 the
    # learned pulls timed out 6-7 cm out (runs/skills_hpA, 2026-12-21).
    max_steps: 260
    demo_episodes: 50                 # SAC from demonstrations, as grasp
    demo_batch_fraction: 0.5
    bc_pretrain_steps: 3000
    critic_pretrain_steps: 3000
    # v5 (2026-12-24): the BC term weighted 50 and SAC at lr 1e-4 (at 3e-4 validation success swung 0.0-0.85
    # between checkpoints 2.5k steps apart), 25k steps with a checkpoint every 2.5k, the best chosen on validation
    # seeds (`vtdp skills select`). README "Horizontal pull v5".
    bc_weight: 50.0                   # actor updates keep a behaviour-cloning term (train.add_bc_regularizer)
    sac: {learning_rate: 0.0001}
    total_steps: 25000
    checkpoint_every_steps: 2500
    start_clearance_m: 0.02
    # Proximity speed scaling (base.SkillEnv.command): within 3 cm of the cabinet (stem and cap included) the
    # translation bound is 3 mm/step. The solver pulled through a finger resting on the cap at 3 mm/step
    # without a stop; SAC's pulls at 5 mm/step and faster stopped on it (45-54 N).
    slow_zone_m: 0.03
    slow_translation_scale: 0.3
    action_axes: [ax, ay, az, ac]
    success_tolerance_m: 0.015
    hold_steps: 3
    # CP's cabinet stands at yaw +-0.12 rad and y 0.10-0.16 m: the start TCP is yawed with the cabinet (as the
    # executor's approach aligns it) and the handle is observed from the TCP (horizontal_pull.py).
    tool_frame_observation: 1
    # As grasp: a failure (protective stop) must cost more than the rest of a far-away episode (-20 at gamma
    # 0.95), and the bonus must still be visible after a ~30-step reach + clamp + pull (50 x 0.95^30 = 11).
    # PC_p as grasp (premature_closure, near_m): the BC clone of the solver closed 4-6 cm above the stem.
    # opening_progress_per_cm: paid per cm of opening gained in a step, taken back per cm lost (horizontal_pull.py).
    reward: {success: 50.0, failure: 25.0, protective_stop: 10.0, premature_closure: 0.3, near_m: 0.02,
             opening_progress_per_cm: 4.0}
    randomization:
      goal_opening_m: [0.08, 0.14]
      drawer_mass_kg: [0.4, 0.7]      # as CP.yaml
      slide_friction_n: [2.0, 4.0]
      cabinet_x_m: [0.60, 0.68]
      # centred on CP's placements (y 0.10-0.16): trained on [-0.05, 0.16] the v4 recipe reached 0.95 here but
      # pulled worse inside CP (0.81 task success over 80 episodes against v3's 0.89)
      cabinet_y_m: [0.06, 0.18]
      cabinet_yaw_rad: [-0.12, 0.12]
      # Learned reach: TCP start 10-20 cm from the handle, in front of (azimuth about the cabinet's front
      # normal) and above it.
      start_distance_m: [0.10, 0.20]
      start_elevation_rad: [0.3, 1.3]
      start_azimuth_rad: [-0.8, 0.8]
  open_lid:
    # Skills v2 item 6 (new skill, config/skills.yaml "Open lid"): with the OP lid's knob pinched, swing the
    # hinged lid open along its arc to a goal angle (sim_bridge/skill_envs/lid_open.py). The box, lid mass,
    # hinge friction and placement come from config/tasks/OP.yaml. Tool x/z + rotation about the pinch axis
    # (parallel to the hinge) + gripper. The scripted solver needs ~70-110 steps (0.01-0.02 rad/step).
    max_steps: 150
    action_axes: [ax, az, ary, ac]
    # 3 of 4 starts are hand-overs recorded in OP (the committed knob Grasp, executor.yaml as committed):
    # `vtdp skills handovers --task OP --before open_lid --episodes 150 --seed 5000 --out
    # config/handovers/OP_open_lid.json --loopback`. From them the checkpoint trained on the set-up alone opened
    # the lid in 0.625 of 40 episodes (the knob slid out past the fingertips), as in OP (0.62 of its tries).
    start_bank: config/handovers/OP_open_lid.json
    start_bank_share: 0.75
    checkpoint_every_steps: 5000
    success_tolerance_rad: 0.05      # goals from 1.25 rad: a success leaves the lid open (>= 1.2) for OP
    hold_steps: 3
    demo_episodes: 30                 # SAC from demonstrations (LidOpenOracle), as grasp and horizontal_pull
    demo_batch_fraction: 0.5          # the grasp recipe: half of every batch from the demos, BC + critic pretraining
    bc_pretrain_steps: 3000
    critic_pretrain_steps: 3000
    # The deterministic BC clone opens the lid (4 of 4 eval seeds), but without a BC term SAC's first updates
    # undid it: 0 successes in 4.7k steps, the knob lost after 6-20 steps. As horizontal_pull, actor updates keep a
    # behaviour-cloning term (train.add_bc_regularizer).
    bc_weight: 10.0
    # As grasp: losing the knob (failure) must cost more than the rest of a slow episode, and the bonus must
    # still count after ~100 steps of arc. angle_progress_per_rad (lid_open.py): paid per rad gained toward the
    # goal, taken back per rad lost. Without it, at gamma 0.95 the solver's episodes were worth less than holding
    # still (F_p: discounted return -39 vs -27) and letting go (failure 25) about as much as holding; with 50 /
    # rad and failure 40: solver -20..-22, holding still -27, letting go at once -35 (F_p; no-F_p: +4, -15, -35).
    reward: {success: 50.0, failure: 40.0, protective_stop: 10.0, angle_progress_per_rad: 50.0}
    randomization:
      initial_grip_n: [2.5, 8.0]      # per finger, at the start pinch (OP's knob Grasp hands over 2.6-4 N)
      goal_angle_rad: [1.25, 1.5]     # OP counts the lid open from 1.2 rad; the hinge stop is at 2.0
      # the knob between the pads at a set-up start (tool frame, m): OP hands over 5.6-9.6 mm along x,
      # 1-1.5 mm along y, 6-9 mm below the TCP (the set-up alone pinched it centred, 4 mm below)
      start_knob_in_tool_m: [[-0.004, 0.012], [-0.002, 0.002], [0.003, 0.010]]
