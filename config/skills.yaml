# Atomic skill library: the knowledge base the VLM planner reads (VASK). One entry per skill.
# Each description states the skill's contact-force character, as the paper's skill library does.
#
# Machine-readable planning fields (all optional; vtdp_ros/skills/library.py validates them at load and
# the planner's symbolic feasibility check in vtdp_ros/planner/plan_validation.py uses them):
#   gripper_before:   gripper states the skill may start from; default: any state.
#   gripper_after:    gripper state after the skill; default: unchanged.
#     States: empty    = gripper open, nothing held (the start of every plan)
#             holding  = a free object, or a handle/lid knob, held between the pads
#             clamping = a fixed articulated handle (drawer) clamped after horizontal_pull
#   required:         parameter names a plan step must give (every one of them); default: none.
#   required_one_of:  alternative groups of parameter names; a step must give every name of at least
#                     one group (move: a position or an object); default: no such constraint.
version: 1
skills:
  - name: Grasp
    id: grasp
    learned: true            # SAC policy in models/skills/grasp/
    description: >-
      Move the gripper to the object and perform a grasp, considering normal contact forces to avoid
      damaging the object: close only until both tactile pads report a stable, gentle squeeze, then
      lift the object off its support.
    contact_forces: [normal]
    parameters:
      target_object: {type: string, description: "name of the object to grasp (e.g. block, cup, drawer_handle)"}
      target_lift_m: {type: number, default: 0.05, minimum: 0.0, maximum: 0.15, description: "lift height after grasping"}
    preconditions: ["gripper is empty and open", "target object is reachable and free to be lifted"]
    postconditions: ["object held by both pads", "object lifted by target_lift_m"]
    gripper_before: [empty]
    gripper_after: holding
    required: [target_object]
  - name: Rotate
    id: rotate
    learned: true
    description: >-
      Rotate the grasped object about the axis through both pads by a given angle (negative tips it to
      pour, about -1.8 rad; positive turns up to about 1.2 rad), considering the torque and shear forces on
      the tactile pads so the object does not slip.
    contact_forces: [normal, shear, torque]
    parameters:
      angle_rad: {type: number, minimum: -1.8, maximum: 1.8, description: "signed rotation about the TCP y axis (the pinch axis)"}
    preconditions: ["an object is held by both pads", "enough free space around the object to rotate"]
    postconditions: ["object rotated by angle_rad", "object still held"]
    gripper_before: [holding]
    gripper_after: holding
    required: [angle_rad]
  - name: Move
    id: move
    learned: true
    description: >-
      Move the grasped object to a target position in free space, considering the combination of
      normal force, shear force and torque caused by the multidirectional motion so that the object is
      neither dropped nor squeezed harder than needed.
    contact_forces: [normal, shear, torque]
    parameters:
      target_position_m: {type: array, items: number, length: 3, description: "target object position, base frame"}
      target_object: {type: string, description: "name of an object to move above (alternative to a position)"}
    preconditions: ["an object is held by both pads"]
    postconditions: ["held object within 2 cm of the target position", "object still held"]
    gripper_before: [holding]
    gripper_after: holding
    required_one_of: [[target_position_m], [target_object]]
  - name: Lateral move
    id: lateral_move
    learned: true
    description: >-
      Slide the grasped object along the support surface in one horizontal direction, combining a
      vertical grasping force with a unidirectional pushing force (e.g. pushing a lid or sliding an
      object into place) without lifting it.
    contact_forces: [normal, shear]
    parameters:
      heading_rad: {type: number, description: "direction of travel in the base frame, about z"}
      distance_m: {type: number, minimum: 0.0, maximum: 0.2}
    preconditions: ["an object resting on a surface is held by both pads"]
    postconditions: ["object displaced by distance_m along heading_rad", "object still on the surface"]
    gripper_before: [holding]
    gripper_after: holding
    required: [heading_rad, distance_m]
  - name: Horizontal pull
    id: horizontal_pull
    learned: true
    description: >-
      Clamp a handle (e.g. of a drawer) and pull it horizontally, primarily involving the clamping
      (normal) force and the horizontal friction (shear) force on the pads; pull steadily so the grip
      does not slip off the handle.
    contact_forces: [normal, shear]
    parameters:
      target_object: {type: string, description: "the handle to pull (e.g. drawer_handle)"}
      opening_m: {type: number, minimum: 0.0, maximum: 0.16, description: "how far to pull it out"}
    preconditions: ["gripper is open around the handle"]
    postconditions: ["the articulated part opened by opening_m"]
    gripper_before: [empty]
    gripper_after: clamping
    required: [opening_m]
  - name: Open lid
    id: open_lid
    learned: true            # SAC policy in models/skills/open_lid/ (Skills v2 item 6; training pending)
    description: >-
      With the knob of a hinged lid held between the pads, swing the lid open along its arc about the
      hinge to a goal angle, turning the wrist with the lid; considers the normal force of the pinch and
      the shear and torque that the lid's weight and hinge friction put on the pads, so the knob neither
      slips out nor is squeezed harder than needed.
    contact_forces: [normal, shear, torque]
    parameters:
      target_object: {type: string, description: "the knob of the lid to open (the one being held)"}
      lid_angle_rad: {type: number, default: 1.35, minimum: 0.0, maximum: 2.0, description: "lid angle to open to (closed = 0)"}
    preconditions: ["the knob of a hinged lid is held by both pads", "room for the lid to swing up"]
    postconditions: ["the lid opened to lid_angle_rad", "knob still held"]
    gripper_before: [holding]
    gripper_after: holding
  - name: Open
    id: open
    learned: false           # a primitive: open the gripper and retreat upwards
    description: >-
      Open the gripper to release the held object (placing it where it is) and retreat upwards; the
      contact forces drop to zero.
    contact_forces: []
    parameters:
      retreat_m: {type: number, default: 0.05, minimum: 0.0, maximum: 0.15}
    preconditions: ["an object is held or the gripper touches something"]
    postconditions: ["gripper open and clear of the object"]
    gripper_before: [holding, clamping]
    gripper_after: empty
