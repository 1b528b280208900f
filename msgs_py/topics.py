"""The one topic contract: every topic and service name, message type, QoS profile and frame id.

Names and frames mirror the real drivers (realsense-ros, Universal_Robots_ROS2_Driver, a GelSight
Mini node) so that on hardware a user swaps publishers, not subscribers. Nothing outside this
module spells a topic string; code refers to the constants below (or to :func:`pad_topics`).

Importing this module imports no rclpy; :func:`qos_profile` and :func:`msg_class` resolve lazily.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Literal

# ---- frames -------------------------------------------------------------------------------
BASE_FRAME = "base"  # UR driver: tcp_pose_broadcaster frame_id
TOOL0_FRAME = "tool0"  # UR flange; F/T broadcaster and servo command frame
CAMERA_DEPTH_FRAME = "camera_depth_optical_frame"
CAMERA_COLOR_FRAME = "camera_color_optical_frame"
PAD_SIDES = ("left", "right")


def pad_frame(side: str) -> str:
    """Frame of a GelSight Mini gel pad: z = gel surface normal, pointing out of the gel."""
    _check_side(side)
    return f"gelsight_{side}_pad"


# ---- QoS ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class QosSpec:
    """A QoS profile without importing rclpy."""

    reliability: Literal["reliable", "best_effort"]
    durability: Literal["volatile", "transient_local"]
    depth: int


QOS: dict[str, QosSpec] = {
    # realsense-ros default for images/clouds (SYSTEM_DEFAULT: reliable, volatile)
    "sensor": QosSpec("reliable", "volatile", 5),
    # consumer side of heavy sensor streams: only the newest sample matters
    "sensor_latest": QosSpec("reliable", "volatile", 1),
    "state": QosSpec("reliable", "volatile", 10),
    # every command counts in lockstep mode: keep a queue
    "command": QosSpec("reliable", "volatile", 20),
    "latched": QosSpec("reliable", "transient_local", 1),
    "events": QosSpec("reliable", "volatile", 100),
    "clock": QosSpec("reliable", "volatile", 1),
    # recorder side: deep queue so bursts are not dropped
    "record": QosSpec("reliable", "volatile", 200),
}


def qos_profile(name_or_spec: str | QosSpec) -> Any:
    """rclpy QoSProfile for a profile name (see ``QOS``) or a QosSpec."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    spec = QOS[name_or_spec] if isinstance(name_or_spec, str) else name_or_spec
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == "transient_local" else DurabilityPolicy.VOLATILE
        ),
    )


# ---- topics -------------------------------------------------------------------------------
@dataclass(frozen=True)
class TopicSpec:
    """One topic: name, ROS type ('pkg/msg/Type'), QoS profile name, frame id ('' = none).

    ``semantic`` names the msgs_py.semantic kind carried as JSON for std_msgs/String topics.
    """

    name: str
    msg_type: str
    qos: str
    frame_id: str
    description: str
    semantic: str | None = None

    @property
    def msg_class(self) -> type:
        return msg_class(self.msg_type)


@dataclass(frozen=True)
class ServiceSpec:
    """One service: name and ROS type ('pkg/srv/Type')."""

    name: str
    srv_type: str
    description: str

    @property
    def srv_class(self) -> type:
        return msg_class(self.srv_type)


def msg_class(ros_type: str) -> type:
    """Python class for 'pkg/msg/Type' or 'pkg/srv/Type'."""
    package, kind, name = ros_type.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


_IMAGE, _INFO, _CLOUD = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "sensor_msgs/msg/PointCloud2"
_POSE, _WRENCH, _JOINTS = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/WrenchStamped",
    "sensor_msgs/msg/JointState",
)
_STRING = "std_msgs/msg/String"

# realsense-ros (camera_namespace=camera, camera_name=camera)
CAMERA_DEPTH = TopicSpec(
    "/camera/camera/depth/image_rect_raw", _IMAGE, "sensor", CAMERA_DEPTH_FRAME, "D415 depth, 16UC1, mm"
)
CAMERA_DEPTH_INFO = TopicSpec(
    "/camera/camera/depth/camera_info", _INFO, "sensor", CAMERA_DEPTH_FRAME, "depth intrinsics"
)
CAMERA_COLOR = TopicSpec("/camera/camera/color/image_raw", _IMAGE, "sensor", CAMERA_COLOR_FRAME, "D415 color, rgb8")
CAMERA_COLOR_INFO = TopicSpec(
    "/camera/camera/color/camera_info", _INFO, "sensor", CAMERA_COLOR_FRAME, "color intrinsics"
)
CAMERA_POINTS = TopicSpec(
    "/camera/camera/depth/color/points", _CLOUD, "sensor", CAMERA_DEPTH_FRAME, "D415 cloud x,y,z,rgb (m)"
)
# No tf2 here: the camera extrinsic (pose of the depth optical frame in base) is a latched pose.
CAMERA_EXTRINSICS = TopicSpec(
    "/vtdp/extrinsics/camera_depth_optical_frame", _POSE, "latched", BASE_FRAME, "T_base_camera as a pose"
)

# Universal_Robots_ROS2_Driver
JOINT_STATES = TopicSpec("/joint_states", _JOINTS, "state", "", "UR joints, rad, rad/s")
TCP_POSE = TopicSpec("/tcp_pose_broadcaster/pose", _POSE, "state", BASE_FRAME, "TCP pose in base")
FT_WRENCH = TopicSpec("/force_torque_sensor_broadcaster/wrench", _WRENCH, "state", TOOL0_FRAME, "F/T at tool0")
TWIST_CMD = TopicSpec(
    "/servo_node/delta_twist_cmds",
    "geometry_msgs/msg/TwistStamped",
    "command",
    TOOL0_FRAME,
    "Cartesian velocity command (m/s, rad/s) in tool0; one message = one control step in lockstep",
)
UR_JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)

# parallel gripper (absolute width target, like a Robotiq/OnRobot driver's position command)
GRIPPER_JOINT = "gripper_width"
GRIPPER_CMD = TopicSpec("/gripper/command", _JOINTS, "command", "", "target opening width (m), name gripper_width")
GRIPPER_STATE = TopicSpec("/gripper/joint_states", _JOINTS, "state", "", "opening width (m), name gripper_width")

# safety_node's output: the only command topics the hardware drivers (ur_rtde_node, gripper_node) listen on; on
# the sim graph sim_robot is remapped onto them. Command sources (executor, policy, teleop) keep publishing
# TWIST_CMD / GRIPPER_CMD, which safety_node filters (velocity, workspace, contact force, stale inputs).
SAFE_TWIST_CMD = TopicSpec(
    "/vtdp/safety/twist_cmd", "geometry_msgs/msg/TwistStamped", "command", TOOL0_FRAME,
    "TWIST_CMD after safety_node (m/s, rad/s in tool0)",
)
SAFE_GRIPPER_CMD = TopicSpec(
    "/vtdp/safety/gripper_cmd", _JOINTS, "command", "", "GRIPPER_CMD after safety_node (width m; effort: force N)"
)
# ur_rtde_node: connection, RTDE safety mode (protective / emergency stop) and streaming state as JSON
ROBOT_STATUS = TopicSpec("/ur_rtde/status", _STRING, "latched", "", "UR connection + safety mode (JSON)")

CLOCK = TopicSpec("/clock", "rosgraph_msgs/msg/Clock", "clock", "", "simulation time")
DIAGNOSTICS = TopicSpec("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "events", "", "watchdogs, rejects")

# policy-ready clouds from twin_merger_node
POLICY_VISUAL = TopicSpec("/vtdp/policy/visual_points", _CLOUD, "sensor", BASE_FRAME, "cropped visual cloud, 256 pts")
POLICY_TACTILE = TopicSpec("/vtdp/policy/tactile_points", _CLOUD, "sensor", BASE_FRAME, "both pads, 128 pts")
# the D415 colour frame area-resized to N x N for the RGB policy variants (datagen; sim_depth_camera_node in the graph)
POLICY_RGB = TopicSpec("/vtdp/policy/rgb", _IMAGE, "sensor", CAMERA_COLOR_FRAME, "D415 colour, N x N rgb8")

# semantic JSON messages (msgs_py.semantic)
TASK_REQUEST = TopicSpec("/vtdp/task_request", _STRING, "events", "", "task episode request", "task_request")
EPISODE_EVENTS = TopicSpec("/vtdp/episode_events", _STRING, "events", "", "episode life cycle", "episode_event")
SKILL_PLAN = TopicSpec("/vtdp/skill_plan", _STRING, "latched", "", "validated skill plan", "skill_plan")
SKILL_STATUS = TopicSpec("/vtdp/skill_status", _STRING, "events", "", "skill execution status", "skill_status")

# SIM ONLY, PRIVILEGED: the simulator's ground truth after every step (every body's pose, velocity and joint
# state, the gripper's target width, the pads' contact forces, the step's whole-hand contact accounting, the
# protective stop and the task's own success predicate) as JSON (vtdp_ros/graph/privileged.py). Published by
# sim_robot only with ``publish_privileged: true`` (config/graphs/sim_datagen.yaml), read by skill_executor_node
# to run the skills (trained on privileged state); a real cell has no such topic, and policies never read it.
PRIVILEGED_STATE = TopicSpec(
    "/sim/privileged/state", _STRING, "record", "", "SIM ONLY privileged ground truth (JSON; not on hardware)"
)

# VASK planner (vlm_planner_node): a planning request in; the validated plan goes out on SKILL_PLAN (latched,
# so a late executor still gets the last plan); progress and failures of planning on PLANNER_STATUS, as
# SkillStatus with step_index -1 (the plan as a whole). A separate request topic from TASK_REQUEST: the
# episode driver asks for a plan once the cell has reset, so the planner sees the new scene.
PLAN_REQUEST = TopicSpec(
    "/vask/task_request", _STRING, "events", "", "plan a task from its instruction + the newest RGB", "task_request"
)
PLANNER_STATUS = TopicSpec(
    "/vask/planner_status", _STRING, "events", "", "planning running/succeeded/failed (step_index -1)", "skill_status"
)

# services
SIM_RESET = ServiceSpec(
    "/sim/reset",
    "std_srvs/srv/Trigger",
    "reset the simulated cell to the sim_robot node's 'task' and 'seed' parameters (set them first)",
)
SIM_ROBOT_NODE = "sim_robot"  # node name whose task/seed parameters SIM_RESET uses


def _check_side(side: str) -> None:
    if side not in PAD_SIDES:
        raise ValueError(f"pad side must be one of {PAD_SIDES}, got {side!r}")


@dataclass(frozen=True)
class PadTopics:
    """The four topics of one GelSight Mini pad."""

    points: TopicSpec
    depth: TopicSpec
    contact: TopicSpec
    pose: TopicSpec


def pad_topics(side: str) -> PadTopics:
    """Topics of the GelSight Mini on the ``left`` or ``right`` finger."""
    _check_side(side)
    frame = pad_frame(side)
    root = f"/gelsight/{side}"
    return PadTopics(
        points=TopicSpec(f"{root}/points", _CLOUD, "sensor", frame, "gel penetration cloud (m) in the pad frame"),
        depth=TopicSpec(f"{root}/depth/image_raw", _IMAGE, "sensor", frame, "gel penetration depth, 32FC1, m"),
        contact=TopicSpec(
            f"{root}/contact_wrench", _WRENCH, "sensor", frame, "normal = force.z, shear = force.xy, torque.z"
        ),
        pose=TopicSpec(f"{root}/pad_pose", _POSE, "sensor", BASE_FRAME, "pad frame pose in base"),
    )


def pad_image_topic(side: str) -> TopicSpec:
    """The real GelSight Mini's camera image (gelsight_node only; the simulated pads have no image)."""
    _check_side(side)
    return TopicSpec(f"/gelsight/{side}/image_raw", _IMAGE, "sensor", pad_frame(side), "GelSight Mini camera, rgb8")


def all_topics() -> list[TopicSpec]:
    """Every topic of the contract."""
    specs = [value for value in globals().values() if isinstance(value, TopicSpec)]
    for side in PAD_SIDES:
        pads = pad_topics(side)
        specs += [pads.points, pads.depth, pads.contact, pads.pose]
    return specs


def topic_by_name(name: str) -> TopicSpec:
    """The TopicSpec of a topic name; KeyError when it is not in the contract."""
    for spec in all_topics():
        if spec.name == name:
            return spec
    raise KeyError(f"topic {name!r} is not in the contract")


# topic groups by publisher, used by launchers and tests to know what must be alive
# /clock is published only where the stamps are sim time (lockstep): in real time they are wall time
SIM_ROBOT_TOPICS = [JOINT_STATES, TCP_POSE, FT_WRENCH, GRIPPER_STATE]
SIM_CAMERA_TOPICS = [
    CAMERA_DEPTH,
    CAMERA_DEPTH_INFO,
    CAMERA_COLOR,
    CAMERA_COLOR_INFO,
    CAMERA_POINTS,
    CAMERA_EXTRINSICS,
]


def sim_tactile_topics() -> list[TopicSpec]:
    """All pad topics of both pads."""
    out = []
    for side in PAD_SIDES:
        pads = pad_topics(side)
        out += [pads.points, pads.depth, pads.contact, pads.pose]
    return out


MERGER_TOPICS = [POLICY_VISUAL, POLICY_TACTILE]


def _contract() -> dict[str, TopicSpec]:
    out = {
        key.lower(): value
        for key, value in globals().items()
        if isinstance(value, TopicSpec) and not key.startswith("_")
    }
    for side in PAD_SIDES:
        pads = pad_topics(side)
        out.update(
            {
                f"gelsight_{side}_points": pads.points,
                f"gelsight_{side}_depth": pads.depth,
                f"gelsight_{side}_contact": pads.contact,
                f"gelsight_{side}_pose": pads.pose,
            }
        )
    return out


# Stable keys for config files (config names topics by key, never by string): e.g. "camera_points".
CONTRACT: dict[str, TopicSpec] = _contract()
_PAD_POSES = [pad_topics(side).pose for side in PAD_SIDES]
GROUPS: dict[str, list[TopicSpec]] = {
    # publisher groups of the simulated cell
    "sim_robot": SIM_ROBOT_TOPICS,
    "sim_clock": [CLOCK],            # sim_robot in lockstep mode only
    "sim_tactile": sim_tactile_topics(),
    "sim_camera": SIM_CAMERA_TOPICS,
    "merger": MERGER_TOPICS,
    # hardware drivers (what real_graph.py checks)
    "ur_driver": [JOINT_STATES, TCP_POSE, FT_WRENCH],
    "gripper": [GRIPPER_STATE],
    "realsense": [CAMERA_DEPTH, CAMERA_DEPTH_INFO, CAMERA_COLOR, CAMERA_COLOR_INFO, CAMERA_POINTS],
    "gelsight": [s for s in sim_tactile_topics() if s not in _PAD_POSES],
    "pad_poses": _PAD_POSES,
    # others
    "semantic": [TASK_REQUEST, EPISODE_EVENTS, SKILL_PLAN, SKILL_STATUS],
    "planner": [PLAN_REQUEST, SKILL_PLAN, PLANNER_STATUS],
    "commands": [TWIST_CMD, GRIPPER_CMD],
    "safe_commands": [SAFE_TWIST_CMD, SAFE_GRIPPER_CMD],
}


def resolve_topics(keys: list[str]) -> list[TopicSpec]:
    """TopicSpecs for config entries: contract keys ("joint_states") or groups ("group:sim_tactile")."""
    out: list[TopicSpec] = []
    for key in keys:
        if key.startswith("group:"):
            group = key.removeprefix("group:")
            if group not in GROUPS:
                raise KeyError(f"unknown topic group {group!r}; known: {sorted(GROUPS)}")
            specs = GROUPS[group]
        elif key in CONTRACT:
            specs = [CONTRACT[key]]
        else:
            raise KeyError(f"unknown topic key {key!r}; known: {sorted(CONTRACT)}")
        out += [s for s in specs if s not in out]
    return out
