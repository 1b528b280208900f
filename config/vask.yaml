# VASK planner knowledge base and VLM endpoint (vtdp_ros/planner/knowledge_base.py loads and validates it).
# The knowledge base the VLM reads is: operational_context + the skill library (config/skills.yaml, rendered
# with names, ids, descriptions, contact forces, parameter schemas and gripper pre/post states)
# + system_prompt (role, guidelines, answer format) + the scene objects of the task.
version: 1

operational_context: >-
  You control a UR5 six-axis arm with a parallel two-finger gripper (opening 0 to 8.5 cm). Each finger
  carries a GelSight Mini tactile pad, so every skill senses the normal force, the shear force (2-D) and
  the torque on both pads while it runs. A RealSense D415 camera is mounted above the table, in front of
  the robot, looking back at the workspace: the robot base is at the top of the image and the base +y
  direction points to the image's right. The robot base frame has x forward (away from the robot), y to
  the left of the robot, z up; the table top is at z = 0 and the workspace spans about x 0.3 to 0.7 m,
  y -0.25 to 0.25 m. All positions are metres in this base frame, all angles radians. The gripper starts
  every task empty and open, pointing straight down above the table centre. The objects are light and
  delicate: a gentle task is one done with the smallest contact forces that still hold the object
  securely, so that nothing is squeezed, dropped or knocked over.

system_prompt:
  role: >-
    You are the task planner of a gentle robotic manipulation system (VASK: Visual Language with Atomic
    Skills). Given a natural-language instruction and an RGB image of the scene, decompose the task into
    a sequence of atomic skills taken only from the skill library below. The skills are force-aware
    policies learned beforehand; you choose which skill runs when and with which parameters, you do not
    control the robot directly.
  guidelines:
    - "Analyse each sub-task first: which object is touched, and which contact forces (normal, shear, torque) that interaction involves."
    - "Then pick the skill whose contact-force description matches that interaction (for example, pulling a drawer handle involves a clamping normal force and a horizontal friction force: Horizontal pull)."
    - "Respect each skill's gripper state before and after: a plan starts with the gripper empty; Grasp and Horizontal pull need it empty; Rotate, Move and Lateral move need an object held; Open releases what is held or clamped."
    - "Give every required parameter, use only the parameters listed for a skill, and keep numbers inside their stated ranges."
    - "Refer to objects only by the scene object names listed for the task."
  answer_format: |-
    Answer with a single JSON object and nothing else (no prose before or after it):
    {"reasoning": "<short analysis of the sub-tasks and their contact forces>",
     "steps": [{"skill": "<skill id>", "params": {"<parameter>": <value>}, "description": "<what this step does>"}]}
    "steps" lists the skills in execution order; "skill" is a skill id from the library (e.g. "grasp");
    "params" holds that skill's parameters (omit a parameter to use its default).

# Scene objects per task (config/tasks/<name>.yaml): the names the planner may use for target_object,
# with what the VLM needs to know about each. Names match the objects and links sim_bridge/tasks builds.
scene_objects:
  OS:
    block: "a small wooden block (4 to 6 cm cube) lying on the table"
    platform: "a flat square platform (12 cm, 4 cm high) to stack the block onto"
  OP:
    box: "a box (16 x 18 x 8 cm) fixed to the table, closed by a lid hinged along its edge nearest the robot"
    lid: "the box's hinged lid; it opens by swinging its far edge up and back towards the robot"
    lid_handle: "the knob on top of the lid near its far (+x) edge; grasp it with target_lift_m 0 (it is fixed to the lid); with the knob held, Open lid (open_lid, lid_angle_rad about 1.35) swings the lid open along its hinge arc (open means past 1.2 rad), then Open releases it"
    object: "a small block (about 4 x 4 x 5 cm) on the table, to be placed inside the box"
  CP:
    cabinet: "a cabinet fixed to the table with one drawer"
    drawer: "the drawer; it slides out along the base -x direction by up to 16 cm"
    drawer_handle: "the drawer's handle; Horizontal pull on it opens the drawer (open means at least 10 cm)"
    object: "a small block (about 4 x 4 x 5 cm) on the table, to be placed inside the drawer"
  PB:
    cup: "a light cup (6 cm wide, 8 cm high) with a small ball inside; grasp it by its side"
    ball: "the small ball inside the cup; it is not grasped, it is poured out by tilting the cup"
    bowl: "a wide bowl (15 cm across) on the table that the ball must end up in"

# The planner backend (vtdp --planner overrides it): grounded = offline, no network or key (MiniLM embeddings
# ground the instruction to skills/sub-goals/objects, a search over the skills' conditions orders the plan);
# smollm2 = offline SmolLM2-135M-Instruct with schema-constrained decoding; keyword = the loopback rule-table
# test fixture (--loopback); endpoint = the OpenAI-compatible VLM below.
planner: grounded

# Bounds every plan is checked against, whichever backend wrote it.
limits:
  max_steps: 12                             # the longest configured plan (OP) has 6
  max_text_chars: 4000                      # the instruction and the raw answer
  workspace_m:                              # move targets (base frame) must lie in this box
    min: [0.25, -0.30, 0.0]
    max: [0.75, 0.30, 0.45]

# The VLM endpoint for `planner: endpoint`: any OpenAI-compatible chat-completions server (vLLM, Ollama,
# DashScope compatible mode, Ark, a hosted API). None is shipped: set base_url and model here or pass
# --base-url and --model.
vlm:
  base_url: null                            # e.g. http://127.0.0.1:8000/v1 (POST {base_url}/chat/completions)
  model: null                               # e.g. Qwen/Qwen2.5-VL-7B-Instruct, the name the server knows it by
  api_key_env: VTDP_VLM_API_KEY             # the key is read from this environment variable, never from a file
  timeout_s: 60
  max_plan_attempts: 3                      # one request plus two corrections after rejected plans
  temperature: 0.0                          # deterministic plans
  max_tokens: 1024
  max_retries: 4                            # per request, on HTTP 429 / 5xx / timeouts (infrastructure errors)
  retry_backoff_s: 1.0                      # first wait, doubled per retry; a Retry-After header wins
  retry_budget_s: 60                        # at most this much waiting over one request's retries
  response_format: auto                     # json_schema, falling back to json_object / none on HTTP 400

# `vtdp vask run --mode waypoints` (the paper's "VLM Planning" baseline, vtdp_ros/planner/waypoints.py): the
# planner writes end-effector waypoints + binary gripper commands, run by a Cartesian P-controller through
# SimWorld.step (its per-step bounds). Offline, the object positions come from the D415 cloud, never from the
# simulator's state: points above the table top are clustered on a top-down grid, and clusters are matched to
# the task's objects by these size / position priors (base frame; from config/tasks/<task>.yaml).
waypoints:
  max_waypoints: 40
  perception:
    table_z_m: 0.0
    min_height_m: 0.012             # above the table top: ~10x the D415 depth noise at 0.5 m
    max_height_m: 0.20              # the arm at its start pose is above this (its TCP is at 0.25 m)
    cell_m: 0.01                    # top-down grid for the connected components
    min_points: 40
  objects:                          # per task: size_m [x, y, z] (x/y compared sorted: yaw free), centre_m [x, y]
    OS:
      block: {size_m: [0.05, 0.05, 0.05], centre_m: [0.45, -0.14]}
      platform: {size_m: [0.12, 0.12, 0.04], centre_m: [0.46, 0.13]}
    OP:
      box: {size_m: [0.16, 0.18, 0.125], centre_m: [0.45, -0.18]}   # box + closed lid + knob
      object: {size_m: [0.04, 0.04, 0.05], centre_m: [0.45, 0.15]}
    CP:
      cabinet: {size_m: [0.24, 0.28, 0.13], centre_m: [0.63, 0.13]}
      object: {size_m: [0.04, 0.04, 0.05], centre_m: [0.41, -0.18]}
    PB:
      cup: {size_m: [0.06, 0.06, 0.08], centre_m: [0.45, -0.13]}
      bowl: {size_m: [0.15, 0.15, 0.05], centre_m: [0.47, 0.12]}
  parts:                            # scene objects seen as a part of another one's cluster
    OP: {lid_handle: {of: box, rule: highest}, lid: {of: box, rule: whole}}
    CP: {drawer_handle: {of: cabinet, rule: front}, drawer: {of: cabinet, rule: front}}
    PB: {ball: {of: cup, rule: whole}}
  controller:
    gain: 0.5                       # fraction of the remaining error commanded per step (then bounded)
    tolerance_m: 0.004
    tolerance_rad: 0.03
    max_steps_per_waypoint: 80      # a waypoint not reached by then is left (contact may block it)
    max_step_m: 0.005               # TCP travel per control step (0.1 m/s; robot.yaml allows 0.01)
    safe_height_m: 0.20             # travel height between objects
    grasp_depth_m: 0.03             # TCP this far below an object's top when grasping (at most to its middle)
    lift_m: 0.08
    place_clearance_m: 0.01
    gripper_stall_m: 0.0003         # a close ends when the measured width changes less than this per step
    max_gripper_steps: 60
    close_step_m: 0.002             # closing speed per control step (40 mm/s at 20 Hz)
    close_squeeze_m: 0.012          # "close" ends with the target this far inside the stalled width: one fixed
                                    # grip setting (~3-4 N per pad on a block), no force feedback
