# VASK plan executor (vtdp_ros/skills/executor.py): how plan steps are bound to a task scene. SI units.
#
# A plan names objects by the planner's scene-object names (config/vask.yaml scene_objects); here each
# name is mapped, per task, to the Task attribute that holds the body (sim_bridge/tasks/*.py) and to a
# `kind`, which says how a skill uses it:
#   rigid     a free rigid box (Task attribute is a sim_bridge.objects.RigidObject): Grasp target;
#             a Move target_object of this kind means "above it" (place_clearance_m over its top)
#   cup       the PB cup (CupWithBall): Grasp target (seen by the grasp policy as a box of the cup's
#             bounding size, with the 12-gon's 30-degree symmetry)
#   lid_handle the OP lid knob (LidBox): Grasp target (a link fixed to the lid)
#   drawer_handle the CP drawer handle (DrawerCabinet): Horizontal pull target
#   platform  a place-on-top target (RigidObject)
#   drawer    the CP drawer's exposed cavity (DrawerCabinet): Move target, above its rim
#   box       the OP box cavity (LidBox): Move target, above its rim
#   bowl      the PB bowl (Bowl): Move target, above its rim
#   fixture   named in the scene but not a valid skill target (cabinet, lid, ball)
version: 1

policies:
  force_penalty: true          # models/skills/<skill>/force_penalty/policy.zip
  deterministic: true

objects:
  OS:
    block: {attribute: block, kind: rigid}
    platform: {attribute: platform, kind: platform}
  CP:
    drawer_handle: {attribute: cabinet, kind: drawer_handle}
    drawer: {attribute: cabinet, kind: drawer}
    cabinet: {attribute: cabinet, kind: fixture}
    object: {attribute: object, kind: rigid}
  OP:
    lid_handle: {attribute: box, kind: lid_handle}
    box: {attribute: box, kind: box}
    lid: {attribute: box, kind: fixture}
    object: {attribute: object, kind: rigid}
  PB:
    cup: {attribute: cup, kind: cup}
    bowl: {attribute: bowl, kind: bowl}
    ball: {attribute: cup, kind: fixture}

binding:
  # Move to a target_object: the held object's bottom this far above the target's top surface / rim.
  place_clearance_m: 0.015
  # Drawer / box: after carrying the object above the rim, one more Move waypoint lowers it to this height
  # (bottom above the cavity floor) before Open, instead of dropping it from above the rim (a 7-9 cm drop
  # tips the 5 cm block over). NOTE: the Move policy was trained on goals level with or above the held
  # object only; this waypoint asks it to descend (out of its training distribution). null: no lowering.
  lower_into_container_m: 0.01
  # Box: aim this far behind the cavity's centre (box +x), away from the opened lid, which stands on the front
  # (hinge) edge and leans back over the cavity (at 1.35 rad its top edge is ~4 cm behind the front wall): at
  # the centre the gripper body and wrist_3_link met it at 620-822 N (OP seeds 1000, 1002). The scripted OP
  # reference aims behind the centre too. The inner depth is 14.4 cm, the object 3.6-4.4 cm.
  box_place_offset_m: 0.03
  # Drawer: aim at the middle of the part of the cavity pulled out in front of the carcass.
  # Bowl: the cup bottom this much above the rim (PB's cup_above_bowl needs 0.01). A -1.8 rad pour about the
  # pinch axis swings the wrist ~5 cm below the TCP: at 0.025 it met the bowl (3 stops in 3 episodes).
  bowl_clearance_m: 0.07
  # Move goals longer than this are split into waypoints, each run by the learned Move policy until its
  # own success condition (the policy was trained on goals within +-12 cm in x, y and 0..10 cm up).
  # null: one goal, however far (the untransformed skill; for the ablation in the report).
  move_max_segment_m: 0.10
  # A corner of the rise / across / descend path closer than this to the last waypoint is dropped, the next leg
  # covers it (null: every corner is a waypoint). After Grasp the rise to OS's carry height is 2-7 mm, inside
  # Move's 2 cm success radius; with the yaw-frame Move that short first leg helps (3 held steps before the
  # carry): OS seeds 0-19 without replanning, first plan 18/20 with null vs 0.02 failing 4 of the 4 seeds probed
  # (1, 8, 12, 19; one protective stop). So null.
  move_min_leg_m: null
  # Grasp with target_lift_m 0 (the OP lid knob, fixed to the lid) is bound as this lift: the grasp env's
  # height reward divides by the target lift, and its success condition is "grasped and lifted by it".
  min_target_lift_m: 0.002
  cup_symmetry_rad: 0.5235987755982988   # 12-gon cup: looks the same every 30 deg (blocks: 90 deg)

# Scripted helper motions (NOT learned skills; recorded as such in every step record and in the JSON):
# a Cartesian proportional approach that only puts the TCP into the learned skill's training start
# distribution (config/skill_training.yaml: 10-20 cm from the object / handle); the learned policy reaches.
scripted_approach:
  enabled: true
  safe_height_m: 0.20           # rise to this TCP height before travelling sideways
  grasp_height_m: 0.15          # TCP this far above the object's centre (grasp trains from 10-20 cm away)
  # TCP offset from the drawer handle's centre in the cabinet frame (front = -x): 15 cm away at 45 deg
  # elevation in front (horizontal_pull trains from 10-20 cm, elevation 0.3-1.3 rad, azimuth +-0.8 rad).
  handle_offset_m: [-0.106, 0.0, 0.106]
  align_yaw_to_handle: true     # TCP x along the cabinet's x (the pull trains with its start TCP yawed with the cabinet)
  gain: 0.5                     # fraction of the remaining error commanded per step (clipped by the world)
  tolerance_m: 0.002
  tolerance_rad: 0.02
  max_steps_per_waypoint: 80
  # A hand still touching an object when the approach starts (a failed pull leaves the fingers on the handle)
  # first opens in place, up to this many steps, before anything moves.
  release_max_steps: 20

# After the last step: hold (zero command) up to this many steps for the objects to come to rest, then
# judge the task with its own success predicate (first step at which it holds ends the wait).
settle_steps: 40

# After a Rotate that leaves the grip tilted at least min_tilt_rad from top-down (a pour), hold still this many
# control steps (20 Hz) before the next step: Rotate ends as soon as its angle is reached, and at 1.8 rad the PB
# ball needs about a second to roll out of the cup. 0: no dwell.
pour_dwell: {steps: 30, min_tilt_rad: 1.2}

# Transitions between plan steps (vtdp_ros/skills/executor/transitions.py). A learned skill ends on its env's
# own success / failure condition (the predicate it was trained with) or after timeout_steps control steps
# (null: the env's training max_steps from config/skill_training.yaml: grasp 80, rotate 70, move/lateral_move 50,
# horizontal_pull 260; a longer time-out runs the policy past the time feature it saw in training).
transitions:
  timeout_steps: {grasp: null, move: null, rotate: null, lateral_move: null, horizontal_pull: null}
  # true: when a learned skill ends (predicate or time-out), an endpoint VLM judges the transition from the
  # current RGB image (a yes/no question, with the client's retries); the offline planners cannot read an
  # image, so with them (and when the endpoint fails) the predicate stays the judge.
  vlm_judge: false
  # after a failed step (not a protective stop), ask the planner again with the failure and the current
  # scene, and continue with the new plan; at most this many times per episode (0: never)
  max_replans: 1
