"""The paper's "VLM Planning" baseline: end-effector waypoints + binary gripper commands instead of skills.

`vtdp vask run --mode waypoints`. A waypoint plan is one JSON object
``{"reasoning": ..., "waypoints": [{"position_m": [x, y, z], "gripper": "open"|"close", "yaw_rad": a,
"roll_rad": b, "description": ...}]}`` (base frame; TCP pointing down at ``yaw_rad`` about base z, then turned by
``roll_rad`` about the TCP x axis, the axis Rotate pours about). It passes the same kind of validation as a skill
plan (:func:`parse_waypoints`: NaN/Infinity rejected at parsing, a bound on the count and the text, every
position inside ``limits.workspace_m``) and is executed by :class:`CartesianController`: a P-controller on the
TCP pose whose every command is the relative 7-D action through ``SimWorld.step``, bounded per step by
config/robot.yaml like everything else; "close" drives the fingers in until the measured width stalls, "open"
opens them fully. No learned skill, no force feedback: that is what the baseline leaves out.

Who writes the waypoints:

- offline (``grounded``, ``keyword``, ``smollm2``): the skill plan of that backend gives the order of the sub-tasks,
  and :func:`place_waypoints` turns each step into waypoints at object positions **estimated from the D415 cloud**
  (:func:`estimate_objects`: points above the table, connected components on a top-down grid, matched to the
  task's objects by the size / position priors of config/vask.yaml ``waypoints``). No privileged state is read.
- ``endpoint``: the VLM writes the waypoints itself (:func:`vlm_waypoints`: the knowledge base, the instruction,
  the image and the objects estimated from the cloud; the schema in the prompt; rejected answers go back with
  the problems, up to ``max_plan_attempts`` times).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from sim_bridge import validation as vd
from sim_bridge.config import config_dir

GRIPPER_STATES = ("open", "close")
RULES = ("highest", "front", "whole")
WAYPOINT_RECORD = "waypoint"
KIND = "waypoint controller"


class WaypointPlanError(ValueError):
    """The answer is not a valid waypoint plan; ``problems`` lists every issue."""

    def __init__(self, problems: list[str]) -> None:
        self.problems = list(problems)
        super().__init__(f"waypoint plan rejected ({len(problems)} problem{'s' if len(problems) != 1 else ''}):\n"
                         + "\n".join(f"- {p}" for p in problems))


class PerceptionError(ValueError):
    """An object of the task could not be found in the camera cloud (named)."""


# ---- config ----------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ObjectPrior:
    size_m: tuple[float, float, float]
    centre_m: tuple[float, float]


@dataclasses.dataclass(frozen=True)
class PartRule:
    of: str
    rule: str


@dataclasses.dataclass(frozen=True)
class WaypointConfig:
    max_waypoints: int
    perception: dict[str, float]
    objects: dict[str, dict[str, ObjectPrior]]
    parts: dict[str, dict[str, PartRule]]
    controller: dict[str, float]


_PERCEPTION = ("table_z_m", "min_height_m", "max_height_m", "cell_m", "min_points")
_CONTROLLER = ("gain", "tolerance_m", "tolerance_rad", "max_steps_per_waypoint", "safe_height_m", "grasp_depth_m",
               "lift_m", "place_clearance_m", "gripper_stall_m", "max_gripper_steps", "close_step_m",
               "close_squeeze_m", "max_step_m")


def load_waypoint_config(path: Path | None = None) -> WaypointConfig:
    """config/vask.yaml ``waypoints`` (every value checked; an error names the key)."""
    path = Path(path) if path is not None else config_dir() / "vask.yaml"
    where = f"{path.name}: waypoints"
    data = vd.mapping(vd.require_key(vd.load_yaml_file(path), "waypoints", path.name), where)
    vd.check_keys(data, ("max_waypoints", "perception", "objects", "parts", "controller"), where)
    perception_data = vd.mapping(vd.require_key(data, "perception", where), f"{where}.perception")
    vd.check_keys(perception_data, _PERCEPTION, f"{where}.perception")
    perception = {k: vd.number(vd.require_key(perception_data, k, f"{where}.perception"), f"{where}.perception.{k}",
                               ge=0 if k in ("table_z_m", "min_height_m") else None,
                               gt=None if k in ("table_z_m", "min_height_m") else 0) for k in _PERCEPTION}
    if perception["max_height_m"] <= perception["min_height_m"]:
        raise vd.ConfigError(f"{where}.perception.max_height_m: expected > min_height_m, got "
                             f"{perception['max_height_m']}")
    controller_data = vd.mapping(vd.require_key(data, "controller", where), f"{where}.controller")
    vd.check_keys(controller_data, _CONTROLLER, f"{where}.controller")
    controller = {k: vd.number(vd.require_key(controller_data, k, f"{where}.controller"), f"{where}.controller.{k}",
                               gt=0) for k in _CONTROLLER}
    objects: dict[str, dict[str, ObjectPrior]] = {}
    for task, entries in vd.mapping(vd.require_key(data, "objects", where), f"{where}.objects").items():
        objects[task] = {}
        for name, prior in vd.mapping(entries, f"{where}.objects.{task}").items():
            w = f"{where}.objects.{task}.{name}"
            prior = vd.mapping(prior, w)
            vd.check_keys(prior, ("size_m", "centre_m"), w)
            size = vd.number_list(vd.require_key(prior, "size_m", w), f"{w}.size_m", length=3)
            centre = vd.number_list(vd.require_key(prior, "centre_m", w), f"{w}.centre_m", length=2)
            if min(size) <= 0:
                raise vd.ConfigError(f"{w}.size_m: expected sizes > 0, got {size}")
            objects[task][name] = ObjectPrior(tuple(size), tuple(centre))  # type: ignore[arg-type]
    parts: dict[str, dict[str, PartRule]] = {}
    for task, entries in vd.mapping(data.get("parts", {}), f"{where}.parts").items():
        parts[task] = {}
        for name, rule in vd.mapping(entries, f"{where}.parts.{task}").items():
            w = f"{where}.parts.{task}.{name}"
            rule = vd.mapping(rule, w)
            vd.check_keys(rule, ("of", "rule"), w)
            of = vd.text(vd.require_key(rule, "of", w), f"{w}.of", choices=list(objects.get(task, {})))
            parts[task][name] = PartRule(of, vd.text(vd.require_key(rule, "rule", w), f"{w}.rule", choices=RULES))
    return WaypointConfig(vd.integer(vd.require_key(data, "max_waypoints", where), f"{where}.max_waypoints", gt=0),
                          perception, objects, parts, controller)


# ---- perception: object positions from the camera cloud --------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ObjectEstimate:
    """What the cloud says about one object (base frame)."""

    name: str
    centre_m: tuple[float, float, float]     # oriented-box centre in x, y; z: half the height
    size_m: tuple[float, float, float]       # oriented-box extents (x along yaw, y across) and height
    yaw_rad: float
    top_z_m: float
    min_x_m: float
    points: int

    def to_dict(self) -> dict[str, Any]:
        return {"centre_m": [round(v, 4) for v in self.centre_m], "size_m": [round(v, 4) for v in self.size_m],
                "yaw_rad": round(self.yaw_rad, 4), "top_z_m": round(self.top_z_m, 4), "points": self.points}


def base_cloud(frame: Any) -> np.ndarray:
    """The D415 cloud (camera optical frame) in the base frame."""
    transform = np.asarray(frame.T_base_camera, float)
    return np.asarray(frame.points_camera, float)[:, :3] @ transform[:3, :3].T + transform[:3, 3]


def clusters(points_base: np.ndarray, perception: Mapping[str, float]) -> list[np.ndarray]:
    """Connected components (8-neighbour, top-down grid) of the points above the table and below the arm."""
    from scipy import ndimage

    table = perception["table_z_m"]
    keep = (points_base[:, 2] > table + perception["min_height_m"]) & (points_base[:, 2] < table
                                                                       + perception["max_height_m"])
    points = points_base[keep]
    if len(points) == 0:
        return []
    cells = np.floor(points[:, :2] / perception["cell_m"]).astype(int)
    cells -= cells.min(axis=0)
    grid = np.zeros(cells.max(axis=0) + 1, bool)
    grid[cells[:, 0], cells[:, 1]] = True
    labels, count = ndimage.label(grid, structure=np.ones((3, 3)))
    per_point = labels[cells[:, 0], cells[:, 1]]
    found = [points[per_point == k] for k in range(1, count + 1)]
    return [c for c in found if len(c) >= perception["min_points"]]


def _describe(name: str, points: np.ndarray, table_z_m: float) -> ObjectEstimate:
    import cv2

    (cx, cy), (sx, sy), angle_deg = cv2.minAreaRect(points[:, :2].astype(np.float32))
    top = float(np.percentile(points[:, 2], 95))
    height = top - table_z_m
    return ObjectEstimate(name, (float(cx), float(cy), table_z_m + height / 2), (float(sx), float(sy), height),
                          math.radians(float(angle_deg)), top, float(points[:, 0].min()), int(len(points)))


def estimate_objects(frame: Any, task: str, config: WaypointConfig) -> dict[str, ObjectEstimate]:
    """Every object of ``task`` (and its parts) from the camera frame; PerceptionError naming what is missing."""
    from scipy.optimize import linear_sum_assignment

    priors = config.objects.get(task)
    if not priors:
        raise PerceptionError(f"config/vask.yaml waypoints.objects has no priors for task {task!r}")
    table = config.perception["table_z_m"]
    found = clusters(base_cloud(frame), config.perception)
    names = list(priors)
    if len(found) < len(names):
        raise PerceptionError(f"task {task}: the camera cloud holds {len(found)} object cluster(s) above the table, "
                              f"the task has {len(names)} ({', '.join(names)})")
    described = [_describe("", c, table) for c in found]
    cost = np.zeros((len(names), len(described)))
    for i, name in enumerate(names):
        prior = priors[name]
        want_xy = sorted(prior.size_m[:2])
        for j, d in enumerate(described):
            have_xy = sorted(d.size_m[:2])
            size = sum(abs(h - w) / w for h, w in zip(have_xy, want_xy, strict=True))
            size += abs(d.size_m[2] - prior.size_m[2]) / prior.size_m[2]
            distance = math.hypot(d.centre_m[0] - prior.centre_m[0], d.centre_m[1] - prior.centre_m[1]) / 0.15
            cost[i, j] = size + distance
    rows, cols = linear_sum_assignment(cost)
    estimates: dict[str, ObjectEstimate] = {}
    for i, j in zip(rows, cols, strict=True):
        estimates[names[i]] = _describe(names[i], found[j], table)
        estimates[f"_{names[i]}_points"] = found[j]  # type: ignore[assignment]
    for part, rule in config.parts.get(task, {}).items():
        points = estimates[f"_{rule.of}_points"]  # type: ignore[index]
        whole = estimates[rule.of]
        if rule.rule == "whole":
            estimates[part] = dataclasses.replace(whole, name=part)
            continue
        if rule.rule == "highest":  # e.g. a lid's knob: the top 1.5 cm of the cluster
            piece = points[points[:, 2] > points[:, 2].max() - 0.015]
            if len(piece) < 3:
                raise PerceptionError(f"task {task}: {part} (highest part of {rule.of}) is not visible in the cloud")
            centre = piece.mean(axis=0)
            estimates[part] = ObjectEstimate(part, (float(centre[0]), float(centre[1]), float(centre[2])),
                                             tuple(float(v) for v in np.ptp(piece, axis=0)),  # type: ignore[arg-type]
                                             whole.yaw_rad, float(piece[:, 2].max()), float(piece[:, 0].min()),
                                             int(len(piece)))
        else:
            # front: on the face towards the robot (-x). The D415 looks at the cell from +x, so that face (and a
            # drawer's pull on it) is hidden behind the cabinet: its place is inferred from the cluster's front
            # edge, half the cluster's height, at its centre across
            x = whole.min_x_m - 0.015
            z = config.perception["table_z_m"] + whole.size_m[2] / 2
            estimates[part] = ObjectEstimate(part, (x, whole.centre_m[1], z), (0.03, 0.03, 0.02), whole.yaw_rad,
                                             z + 0.01, x - 0.015, 0)
    return {k: v for k, v in estimates.items() if not k.startswith("_")}


# ---- waypoint plans ---------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Waypoint:
    position_m: tuple[float, float, float]
    gripper: str = "open"
    yaw_rad: float = 0.0
    roll_rad: float = 0.0
    description: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"position_m": [round(v, 4) for v in self.position_m], "gripper": self.gripper,
                "yaw_rad": round(self.yaw_rad, 4), "roll_rad": round(self.roll_rad, 4),
                "description": self.description}


@dataclasses.dataclass(frozen=True)
class WaypointPlan:
    task: str
    instruction: str
    waypoints: list[Waypoint]
    reasoning: str = ""
    source: str = ""                          # "placed from <backend>'s skill plan" / the endpoint's model

    def to_dict(self) -> dict[str, Any]:
        return {"task": self.task, "instruction": self.instruction, "reasoning": self.reasoning, "source": self.source,
                "waypoints": [w.to_dict() for w in self.waypoints]}


def waypoint_json_schema(max_waypoints: int) -> dict[str, Any]:
    number = {"type": "number"}
    return {"type": "object", "required": ["waypoints"], "additionalProperties": False, "properties": {
        "reasoning": {"type": "string"},
        "waypoints": {"type": "array", "minItems": 1, "maxItems": max_waypoints, "items": {
            "type": "object", "required": ["position_m", "gripper"], "additionalProperties": False, "properties": {
                "position_m": {"type": "array", "items": number, "minItems": 3, "maxItems": 3},
                "gripper": {"type": "string", "enum": list(GRIPPER_STATES)},
                "yaw_rad": number, "roll_rad": number, "description": {"type": "string"}}}}}}


def parse_waypoints(text: str, task: str, instruction: str, limits: Any, max_waypoints: int,
                    source: str = "") -> WaypointPlan:
    """A validated WaypointPlan from an answer (bare JSON, fenced, or inside prose / ``<think>``), else
    WaypointPlanError listing every problem. ``limits``: config/vask.yaml ``limits`` (PlanLimits)."""
    from vtdp_ros.planner.plan_validation import PlanValidationError, extract_plan_json

    try:
        data = extract_plan_json(text, max_chars=limits.max_text_chars)
    except PlanValidationError as error:
        raise WaypointPlanError(error.problems) from None
    problems: list[str] = []
    unknown = sorted(set(data) - {"reasoning", "waypoints"})
    if unknown:
        problems.append(f"answer: unknown keys {unknown}; expected reasoning, waypoints")
    items = data.get("waypoints")
    if not isinstance(items, list) or not items:
        raise WaypointPlanError(problems + ['answer: "waypoints" must be a non-empty list'])
    if len(items) > max_waypoints:
        problems.append(f"waypoints: {len(items)} waypoints, over the limit of {max_waypoints}")
    low, high = np.asarray(limits.workspace_min_m), np.asarray(limits.workspace_max_m)
    waypoints: list[Waypoint] = []
    for index, item in enumerate(items[:max_waypoints]):
        where = f"waypoint {index}"
        if not isinstance(item, dict):
            problems.append(f"{where}: expected an object, got {type(item).__name__}")
            continue
        extra = sorted(set(item) - {"position_m", "gripper", "yaw_rad", "roll_rad", "description"})
        if extra:
            problems.append(f"{where}: unknown keys {extra}")
        position = item.get("position_m")
        if (not isinstance(position, list) or len(position) != 3
                or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in position)):
            problems.append(f"{where}: position_m must be a list of 3 numbers (metres, base frame), got {position!r}")
            continue
        if np.any(np.asarray(position) < low) or np.any(np.asarray(position) > high):
            problems.append(f"{where}: position_m {position} is outside the workspace {low.tolist()}..{high.tolist()}"
                            " (limits.workspace_m)")
        gripper = item.get("gripper")
        if gripper not in GRIPPER_STATES:
            problems.append(f"{where}: gripper must be one of {list(GRIPPER_STATES)}, got {gripper!r}")
        angles = {}
        for key in ("yaw_rad", "roll_rad"):
            value = item.get(key, 0.0)
            if not isinstance(value, int | float) or isinstance(value, bool) or abs(value) > math.pi:
                problems.append(f"{where}: {key} must be a number in [-pi, pi], got {value!r}")
                value = 0.0
            angles[key] = float(value)
        description = item.get("description", "")
        if not isinstance(description, str):
            problems.append(f"{where}: description must be a string")
            description = ""
        waypoints.append(Waypoint(tuple(float(v) for v in position), str(gripper), angles["yaw_rad"],  # type: ignore[arg-type]
                                  angles["roll_rad"], description))
    if problems:
        raise WaypointPlanError(problems)
    reasoning = data.get("reasoning", "")
    return WaypointPlan(task, instruction, waypoints, reasoning if isinstance(reasoning, str) else "", source)


def _clip_to(limits: Any, position: np.ndarray) -> tuple[float, float, float]:
    # a placed waypoint that leaves the workspace box is pulled back inside it (the plan is then still valid)
    low, high = np.asarray(limits.workspace_min_m), np.asarray(limits.workspace_max_m)
    return tuple(float(v) for v in np.clip(position, low, high))  # type: ignore[return-value]


def place_waypoints(plan: Any, estimates: Mapping[str, ObjectEstimate], config: WaypointConfig, limits: Any,
                    start_tcp_m: np.ndarray, source: str = "") -> WaypointPlan:
    """Waypoints for each step of a skill plan at the estimated object positions (the offline placer).

    grasp: above, down to ``grasp_depth_m`` below the top, close, lift; move: across at the safe height, down
    onto the target's top (into a box / the pulled-out drawer); open: open, up; horizontal_pull: down at the pull,
    close, back along -x by the opening, open, up; open_lid (and rotate with a lid's knob held): an arc about the
    lid's hinge (the box's -x edge); rotate otherwise: a roll about the TCP x axis; lateral_move: a horizontal
    shift."""
    c = config.controller
    safe = c["safe_height_m"]
    points: list[Waypoint] = []
    position = np.asarray(start_tcp_m, float).copy()
    gripper, yaw, roll = "open", 0.0, 0.0
    held: str | None = None
    grasp_offset = 0.0  # TCP height above the held object's bottom
    pulled: dict[str, float] = {}

    def add(target: np.ndarray, what: str) -> None:
        nonlocal position
        position = np.asarray(_clip_to(limits, np.asarray(target, float)))
        points.append(Waypoint(tuple(float(v) for v in position), gripper, yaw, roll, what))  # type: ignore[arg-type]

    def need(name: Any, where: str) -> ObjectEstimate:
        if name not in estimates:
            raise PerceptionError(f"{where}: object {name!r} was not estimated from the camera cloud "
                                  f"(found: {', '.join(sorted(estimates))})")
        return estimates[name]

    def lid_arc(angle: float, where: str) -> None:
        """Six waypoints on the knob's circle about the hinge (the box's -x edge, 4.5 cm below its top)."""
        box = need("box", where)
        hinge = np.array([box.min_x_m, position[1], box.top_z_m - 0.045])
        radius = float(np.hypot(position[0] - hinge[0], position[2] - hinge[2]))
        start = math.atan2(position[2] - hinge[2], position[0] - hinge[0])
        for k in range(1, 7):
            theta = start + angle * k / 6
            add(hinge + radius * np.array([math.cos(theta), 0.0, math.sin(theta)]), f"lid arc {k}/6")

    for index, step in enumerate(plan.steps):
        params = step.params or {}
        where = f"plan step {index} ({step.skill})"
        if step.skill == "grasp":
            target = need(params.get("target_object"), where)
            yaw = _wrap_quarter(target.yaw_rad)
            # at most down to the object's middle (a grip near the top lets it pivot between the pads)
            grasp_z = max(target.top_z_m - min(c["grasp_depth_m"], target.size_m[2] / 2),
                          config.perception["table_z_m"] + 0.01)
            add([position[0], position[1], max(position[2], safe)], f"rise before {target.name}")
            add([target.centre_m[0], target.centre_m[1], max(safe, target.top_z_m + 0.08)], f"above {target.name}")
            add([target.centre_m[0], target.centre_m[1], grasp_z], f"down to {target.name}")
            gripper = "close"
            add(position, f"close on {target.name}")
            lift = float(params.get("target_lift_m", 0.05))
            if lift > 0:
                add(position + [0.0, 0.0, max(lift, c["lift_m"])], f"lift {target.name}")
            held = target.name
            grasp_offset = grasp_z - config.perception["table_z_m"]
        elif step.skill == "move":
            target = need(params.get("target_object"), where)
            if target.name == "drawer":  # into the pulled-out drawer: just behind its front panel
                opening = pulled.get("drawer_handle", 0.0)
                x, y = target.min_x_m - opening + 0.05, target.centre_m[1]
                support = target.centre_m[2] - 0.03
            elif target.name == "box":  # the box floor, through the opened top
                x, y = target.centre_m[0], target.centre_m[1]
                support = config.perception["table_z_m"] + 0.01
            elif target.name == "bowl":  # carry over the bowl, high enough to pour
                x, y = target.centre_m[0], target.centre_m[1]
                support = target.top_z_m + 0.04
            else:
                x, y, support = target.centre_m[0], target.centre_m[1], target.top_z_m
            carry = max(safe, support + grasp_offset + 0.05)
            add([position[0], position[1], carry], f"carry {held or 'nothing'} up")
            add([x, y, carry], f"over {target.name}")
            add([x, y, support + grasp_offset + c["place_clearance_m"]], f"down onto {target.name}")
        elif step.skill == "open":
            gripper = "open"
            add(position, "open the gripper")
            add(position + [0.0, 0.0, float(params.get("retreat_m", 0.05))], "retreat up")
            held, roll = None, 0.0
        elif step.skill == "horizontal_pull":
            target = need(params.get("target_object") or "drawer_handle", where)
            opening = float(params.get("opening_m", 0.12))
            yaw = 0.0
            add([position[0], position[1], max(position[2], safe)], "rise")
            add([target.centre_m[0], target.centre_m[1], safe], f"above {target.name}")
            add([target.centre_m[0], target.centre_m[1], target.centre_m[2]], f"down to {target.name}")
            gripper = "close"
            add(position, f"close on {target.name}")
            add(position - [opening, 0.0, 0.0], f"pull {opening:.2f} m along -x")
            pulled[target.name] = opening
            held = target.name
        elif step.skill == "open_lid":  # the knob held: the lid's arc about its hinge, to lid_angle_rad
            if held != "lid_handle":
                raise WaypointPlanError([f"{where}: open_lid needs the lid's knob held (a grasp on lid_handle first)"])
            if "lid_angle_rad" in params:
                lid_angle = float(params["lid_angle_rad"])
            else:  # the knowledge base's default (config/skills.yaml), as the executor takes it
                from vtdp_ros.skills.library import load_skill_library

                lid_angle = float(load_skill_library()["open_lid"].parameters["lid_angle_rad"]["default"])
            lid_arc(lid_angle, where)
        elif step.skill == "rotate":
            angle = float(params.get("angle_rad", 0.0))
            if held == "lid_handle":  # the lid swings about its hinge at the box's -x edge
                lid_arc(angle, where)
            else:
                roll = float(np.clip(roll + angle, -math.pi, math.pi))
                add(position, f"roll by {angle:+.2f} rad")
        elif step.skill == "lateral_move":
            heading, distance = float(params.get("heading_rad", 0.0)), float(params.get("distance_m", 0.1))
            add(position + distance * np.array([math.cos(heading), math.sin(heading), 0.0]), "lateral move")
        else:
            raise WaypointPlanError([f"{where}: no waypoint placement for skill {step.skill!r}"])
    if len(points) > config.max_waypoints:
        raise WaypointPlanError([f"waypoints: {len(points)} placed, over the limit of {config.max_waypoints}"])
    return WaypointPlan(getattr(plan, "task", ""), plan.instruction, points, "", source)


def _wrap_quarter(angle_rad: float) -> float:
    """A box looks the same every 90 deg: the yaw nearest 0."""
    return float((angle_rad + math.pi / 4) % (math.pi / 2) - math.pi / 4)


WAYPOINT_PROMPT = """You control a UR5 with a parallel gripper directly, by end-effector waypoints (no skills).
{context}

Answer with a single JSON object and nothing else:
{{"reasoning": "<short>", "waypoints": [{{"position_m": [x, y, z], "gripper": "open" or "close",
  "yaw_rad": <TCP yaw about base z, 0 = fingers closing along base y>,
  "roll_rad": <turn about the TCP x axis, 0 = pointing down>,
  "description": "<what this waypoint does>"}}]}}
Positions are the TCP (between the finger pads) in the robot base frame, metres; the table top is z = {table_z}.
Every position must lie inside x {x0}..{x1}, y {y0}..{y1}, z {z0}..{z1}. At most {max_waypoints} waypoints.
The TCP moves in a straight line to each waypoint, then the gripper takes the waypoint's state
("close" squeezes until the fingers stall; "open" opens fully)."""


def build_waypoint_messages(config: Any, instruction: str, rgb: np.ndarray, task: str,
                            estimates: Mapping[str, ObjectEstimate], start_tcp_m: np.ndarray,
                            waypoint_config: WaypointConfig) -> list[dict[str, Any]]:
    from vtdp_ros.planner.knowledge_base import encode_png_data_url

    limits = config.limits
    system = WAYPOINT_PROMPT.format(context=config.operational_context.strip(),
                                    table_z=waypoint_config.perception["table_z_m"],
                                    x0=limits.workspace_min_m[0], x1=limits.workspace_max_m[0],
                                    y0=limits.workspace_min_m[1], y1=limits.workspace_max_m[1],
                                    z0=limits.workspace_min_m[2], z1=limits.workspace_max_m[2],
                                    max_waypoints=waypoint_config.max_waypoints)
    objects = {name: config.scene_objects.get(task, {}).get(name, "") for name in estimates}
    seen = {name: {**e.to_dict(), "what": objects.get(name, "")} for name, e in estimates.items()}
    text = (f"Instruction: {' '.join(instruction.split())}\nTask: {task}\n"
            f"The TCP starts at {[round(float(v), 3) for v in start_tcp_m]}, gripper open.\n"
            f"Objects estimated from the depth camera's point cloud (base frame): {json.dumps(seen)}\n"
            "The image shows the scene from the D415 camera. Write the waypoints.")
    return [{"role": "system", "content": system},
            {"role": "user", "content": [{"type": "text", "text": text},
                                         {"type": "image_url", "image_url": {"url": encode_png_data_url(rgb)}}]}]


def vlm_waypoints(client: Any, config: Any, instruction: str, rgb: np.ndarray, task: str,
                  estimates: Mapping[str, ObjectEstimate], start_tcp_m: np.ndarray,
                  waypoint_config: WaypointConfig, source: str = "") -> tuple[WaypointPlan, int]:
    """(plan, attempts) written by a VLM; rejected answers go back with their problems. WaypointPlanError
    after ``max_plan_attempts``; the client's VLMError (infrastructure) propagates."""
    messages = build_waypoint_messages(config, instruction, rgb, task, estimates, start_tcp_m, waypoint_config)
    last: WaypointPlanError | None = None
    for attempt in range(1, config.vlm.max_plan_attempts + 1):
        answer = client.complete(messages)
        try:
            return parse_waypoints(answer, task, instruction, config.limits, waypoint_config.max_waypoints,
                                   source), attempt
        except WaypointPlanError as error:
            last = error
            messages = messages + [{"role": "assistant", "content": answer},
                                   {"role": "user", "content": f"{error}\nFix these problems and answer with the "
                                                               "corrected JSON object only."}]
    assert last is not None
    raise WaypointPlanError([f"no valid waypoint plan after {config.vlm.max_plan_attempts} attempt(s)",
                             *last.problems])


# ---- execution ---------------------------------------------------------------------------------------------
class CartesianController:
    """Runs a WaypointPlan in the world: P-control of the TCP pose, bounded per step, binary gripper."""

    def __init__(self, world: Any, task: Any, config: WaypointConfig, settle_steps: int = 20) -> None:
        self.world = world
        self.task = task
        self.config = config
        self.settle_steps = settle_steps

    def _rotation(self, waypoint: Waypoint) -> np.ndarray:
        from sim_bridge.transforms import tcp_down_rotation

        return tcp_down_rotation(waypoint.yaw_rad) @ Rotation.from_rotvec([waypoint.roll_rad, 0, 0]).as_matrix()

    def _go(self, waypoint: Waypoint) -> str:
        c = self.config.controller
        control = self.world.config.robot.control
        robot = self.world.robot
        target, rotation = np.asarray(waypoint.position_m), self._rotation(waypoint)
        for _ in range(int(c["max_steps_per_waypoint"])):
            tcp = robot.tcp_matrix()
            error = target - tcp[:3, 3]
            rotation_error = Rotation.from_matrix(tcp[:3, :3].T @ rotation).as_rotvec()
            if np.linalg.norm(error) < c["tolerance_m"] and np.linalg.norm(rotation_error) < c["tolerance_rad"]:
                return "success"
            translation = tcp[:3, :3].T @ (c["gain"] * error)
            turn = c["gain"] * rotation_error
            # bounded here as the world bounds it (max_translation_m / max_rotation_rad per control step)
            bound_m = min(control.max_translation_m, c["max_step_m"])
            translation *= min(1.0, bound_m / max(np.linalg.norm(translation), 1e-12))
            turn *= min(1.0, control.max_rotation_rad / max(np.linalg.norm(turn), 1e-12))
            self.world.step(np.concatenate([translation, turn, [0.0]]))
            if self.world.protective_stop:
                return "protective_stop"
        return "not_reached"

    def _grip(self, state: str) -> str:
        c = self.config.controller
        control = self.world.config.robot.control
        robot = self.world.robot
        width_max = self.world.config.robot.gripper.width_max_m
        stalled = 0
        for _ in range(int(c["max_gripper_steps"])):
            if state == "open" and robot.target_gripper_width_m() >= width_max - 1e-9:
                return "success"
            before = robot.gripper_width_m()
            # a binary gripper: full speed open; close at its closing speed until the fingers stall (no force
            # control: how hard it squeezes is what the stall leaves, the baseline's missing gentleness)
            delta = control.max_gripper_delta_m if state == "open" else -min(c["close_step_m"],
                                                                              control.max_gripper_delta_m)
            self.world.step(np.array([0, 0, 0, 0, 0, 0, delta], float))
            if self.world.protective_stop:
                return "protective_stop"
            if state == "close":
                width = robot.gripper_width_m()
                # stalled: not moving with the target close_squeeze_m inside the measured width (the gripper's
                # one fixed grip setting; at the start the fingers lag the target without an object)
                blocked = width - robot.target_gripper_width_m() > c["close_squeeze_m"]
                stalled = stalled + 1 if abs(width - before) < c["gripper_stall_m"] and blocked else 0
                if stalled >= 1 or width < 1e-3:  # the fingers stopped: on an object, or fully closed
                    return "success"
        return "success" if state == "close" else "not_reached"

    def execute(self, plan: WaypointPlan) -> Any:
        """An EpisodeResult (vtdp_ros.skills.executor), one record per waypoint; the task's predicate judges."""
        from sim_bridge.config import load_yaml
        from vtdp_ros.skills.executor import EpisodeResult, StepMeter, StepRecord

        threshold = float(load_yaml(config_dir() / "skill_training.yaml")["defaults"]["contact_threshold_n"])
        meter = StepMeter(self.world, threshold)
        records: list[Any] = []
        gripper = "open"
        try:
            for index, waypoint in enumerate(plan.waypoints):
                meter.take()
                outcome = self._go(waypoint)
                if outcome != "protective_stop" and waypoint.gripper != gripper:
                    grip = self._grip(waypoint.gripper)
                    gripper = waypoint.gripper
                    outcome = grip if grip == "protective_stop" else outcome
                steps, forces = meter.take()
                records.append(StepRecord(index, WAYPOINT_RECORD, KIND, outcome, steps, None, waypoint.to_dict(), 1,
                                          forces, meter.taken_hand))
                if outcome == "protective_stop":
                    break
            for index in range(len(records), len(plan.waypoints)):
                records.append(StepRecord(index, WAYPOINT_RECORD, KIND, "not_run"))
            control_steps = sum(r.steps for r in records)
            settle = 0
            success = self.task.success()
            while not success and settle < self.settle_steps and not self.world.protective_stop:
                self.world.hold()
                settle += 1
                success = self.task.success()
            meter.take()
        finally:
            meter.close()
        stop = self.world.protective_stop_event
        over_budget = control_steps > self.task.max_steps
        task_success = bool(success) and not over_budget and stop is None
        first_bad = next((r for r in records if r.outcome not in ("success",)), None)
        step_failure = None if first_bad is None else f"waypoint[{first_bad.index}]:{first_bad.outcome}"
        failure = None
        if not task_success:
            failure = ("protective_stop" if stop is not None
                       else f"over_task_max_steps({self.task.max_steps})" if over_budget and success
                       else step_failure or "task_predicate_false")
        return EpisodeResult(self.task.name, f"waypoints-{self.task.name}", records, task_success, control_steps, 0,
                             settle, failure, step_failure, None if stop is None else stop.to_dict())
