"""Executor configuration (config/executor.yaml): object bindings, clearances, the scripted approach."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from sim_bridge import validation as vd
from sim_bridge.config import config_dir, load_yaml
from vtdp_ros.skills.executor.transitions import DEFAULT_TRANSITIONS, TransitionConfig

LEARNED_SKILLS = ("grasp", "move", "rotate", "lateral_move", "horizontal_pull", "open_lid")
PRIMITIVES = ("open",)
APPROACH = "approach[scripted]"
KINDS = ("rigid", "cup", "lid_handle", "drawer_handle", "platform", "drawer", "box", "bowl", "fixture")
GRASP_KINDS = ("rigid", "cup", "lid_handle")
MOVE_TARGET_KINDS = ("rigid", "platform", "drawer", "box", "bowl")


class PlanBindingError(ValueError):
    """A plan step cannot be bound to the scene (unknown object, wrong kind of object, missing parameter)."""


# ---- configuration -------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ObjectBinding:
    attribute: str
    kind: str


@dataclasses.dataclass(frozen=True)
class ExecutorConfig:
    force_penalty: bool
    deterministic: bool
    objects: dict[str, dict[str, ObjectBinding]]
    place_clearance_m: float
    bowl_clearance_m: float
    move_max_segment_m: float | None
    cup_symmetry_rad: float
    min_target_lift_m: float
    lower_into_container_m: float | None
    approach: dict[str, Any]
    settle_steps: int
    transitions: TransitionConfig = DEFAULT_TRANSITIONS
    move_min_leg_m: float | None = None
    box_place_offset_m: float = 0.0
    pour_dwell_steps: int = 0              # absent: no dwell after a pour (older executor configs)
    pour_dwell_min_tilt_rad: float = 1.2


def load_executor_config(path: Path | None = None) -> ExecutorConfig:
    """config/executor.yaml, every value checked (booleans only from YAML booleans, distances finite)."""
    path = Path(path) if path is not None else config_dir() / "executor.yaml"
    data = load_yaml(path)
    w = path.name
    get = vd.require_key
    objects: dict[str, dict[str, ObjectBinding]] = {}
    for task, entries in vd.mapping(get(data, "objects", w), f"{w}: objects").items():
        objects[task] = {}
        for name, entry in vd.mapping(entries, f"{w}: objects.{task}").items():
            at = f"{w}: objects.{task}.{name}"
            entry = vd.mapping(entry, at)
            vd.check_keys(entry, ("attribute", "kind"), at)
            objects[task][name] = ObjectBinding(vd.text(get(entry, "attribute", at), f"{at}.attribute"),
                                                vd.text(get(entry, "kind", at), f"{at}.kind", choices=KINDS))
    binding = vd.mapping(get(data, "binding", w), f"{w}: binding")
    policies = vd.mapping(get(data, "policies", w), f"{w}: policies")
    approach = vd.mapping(get(data, "scripted_approach", w), f"{w}: scripted_approach")
    b, a = f"{w}: binding", f"{w}: scripted_approach"
    for key in ("enabled", "align_yaw_to_handle"):
        if key in approach:
            vd.boolean(approach[key], f"{a}.{key}")
    for key in ("safe_height_m", "grasp_height_m", "gain", "tolerance_m", "tolerance_rad"):
        if key in approach:
            vd.number(approach[key], f"{a}.{key}", gt=0)
    for key in ("max_steps_per_waypoint", "release_max_steps"):
        if key in approach:
            vd.integer(approach[key], f"{a}.{key}", gt=0)
    if "handle_offset_m" in approach:
        vd.number_list(approach["handle_offset_m"], f"{a}.handle_offset_m", length=3)
    return ExecutorConfig(
        force_penalty=vd.boolean(get(policies, "force_penalty", f"{w}: policies"), f"{w}: policies.force_penalty"),
        deterministic=vd.boolean(get(policies, "deterministic", f"{w}: policies"), f"{w}: policies.deterministic"),
        objects=objects,
        place_clearance_m=vd.number(get(binding, "place_clearance_m", b), f"{b}.place_clearance_m", ge=0),
        bowl_clearance_m=vd.number(get(binding, "bowl_clearance_m", b), f"{b}.bowl_clearance_m", ge=0),
        # null: one Move goal however far / no lowering into containers (documented ablations)
        move_max_segment_m=vd.number(binding.get("move_max_segment_m"), f"{b}.move_max_segment_m", gt=0,
                                    allow_none=True),
        # null: every corner of the rise-across-descend path is a waypoint, however close to the last one
        move_min_leg_m=vd.number(binding.get("move_min_leg_m"), f"{b}.move_min_leg_m", gt=0, allow_none=True),
        # absent: the cavity's centre (older executor configs)
        box_place_offset_m=vd.number(binding.get("box_place_offset_m", 0.0), f"{b}.box_place_offset_m", ge=0),
        cup_symmetry_rad=vd.number(get(binding, "cup_symmetry_rad", b), f"{b}.cup_symmetry_rad", gt=0),
        min_target_lift_m=vd.number(get(binding, "min_target_lift_m", b), f"{b}.min_target_lift_m", ge=0),
        lower_into_container_m=vd.number(binding.get("lower_into_container_m"), f"{b}.lower_into_container_m",
                                        ge=0, allow_none=True),
        approach=approach,
        settle_steps=vd.integer(get(data, "settle_steps", w), f"{w}: settle_steps", ge=0),
        transitions=_transitions(data.get("transitions"), w),
        **_pour_dwell(data.get("pour_dwell"), w))


def _pour_dwell(data: Any, w: str) -> dict[str, Any]:
    """``pour_dwell``: after a Rotate that leaves the grip tilted at least min_tilt_rad from top-down, hold still
    this many control steps (the content needs time to roll out). Absent: no dwell."""
    if data is None:
        return {}
    at = f"{w}: pour_dwell"
    data = vd.mapping(data, at)
    vd.check_keys(data, ("steps", "min_tilt_rad"), at)
    return {"pour_dwell_steps": vd.integer(vd.require_key(data, "steps", at), f"{at}.steps", ge=0),
            "pour_dwell_min_tilt_rad": vd.number(vd.require_key(data, "min_tilt_rad", at), f"{at}.min_tilt_rad",
                                                 gt=0, le=3.1416)}


def _transitions(data: Any, w: str) -> TransitionConfig:
    """``transitions``: per-skill time-outs (control steps, null = the env's max_steps), the VLM judge switch,
    the replanning bound. Absent: the defaults (training time-outs, no VLM judge, one replanning)."""
    if data is None:
        return DEFAULT_TRANSITIONS
    at = f"{w}: transitions"
    data = vd.mapping(data, at)
    vd.check_keys(data, ("timeout_steps", "vlm_judge", "max_replans"), at)
    timeouts: dict[str, int | None] = {}
    for skill, value in vd.mapping(data.get("timeout_steps", {}), f"{at}.timeout_steps").items():
        if skill not in LEARNED_SKILLS:
            raise vd.ConfigError(f"{at}.timeout_steps.{skill}: not a learned skill (learned: "
                                 f"{', '.join(LEARNED_SKILLS)})")
        timeouts[skill] = vd.integer(value, f"{at}.timeout_steps.{skill}", gt=0, allow_none=True)
    return TransitionConfig(
        timeout_steps=timeouts,
        vlm_judge=vd.boolean(data.get("vlm_judge", DEFAULT_TRANSITIONS.vlm_judge), f"{at}.vlm_judge"),
        max_replans=vd.integer(data.get("max_replans", DEFAULT_TRANSITIONS.max_replans), f"{at}.max_replans", ge=0))

