"""The skill knowledge base (config/skills.yaml), loaded and validated; the Open primitive."""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any

import numpy as np

from sim_bridge.config import ConfigError, config_dir, load_yaml
from sim_bridge.validation import check_value

# The symbolic gripper states the planner simulates through a plan (see config/skills.yaml's header).
GRIPPER_STATES: dict[str, str] = {
    "empty": "gripper open, nothing held (every plan starts here)",
    "holding": "a free object, or a handle/lid knob, held between the pads",
    "clamping": "a fixed articulated handle (e.g. of a drawer) clamped after a horizontal pull",
}


@dataclasses.dataclass(frozen=True)
class SkillEntry:
    name: str
    id: str
    learned: bool
    description: str
    contact_forces: list[str]
    parameters: dict[str, Any]
    preconditions: list[str]
    postconditions: list[str]
    # Planning fields; the defaults (any state, unchanged, nothing required) keep older files loadable.
    gripper_before: list[str] = dataclasses.field(default_factory=lambda: list(GRIPPER_STATES))
    gripper_after: str | None = None
    required: list[str] = dataclasses.field(default_factory=list)
    required_one_of: list[list[str]] = dataclasses.field(default_factory=list)


def load_skill_library(path: Path | None = None) -> dict[str, SkillEntry]:
    path = path or config_dir() / "skills.yaml"
    data = load_yaml(path)
    entries = data.get("skills")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path}: 'skills' must be a non-empty list")
    library = {}
    fields = {f.name for f in dataclasses.fields(SkillEntry)}
    mandatory = {f.name for f in dataclasses.fields(SkillEntry)
                 if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}
    for index, entry in enumerate(entries):
        where = f"{path.name}: skills[{index}]"
        if not isinstance(entry, dict):
            raise ConfigError(f"{where}: must be a mapping")
        missing = mandatory - set(entry)
        if missing:
            raise ConfigError(f"{where}: missing field(s) {sorted(missing)}")
        unknown = set(entry) - fields
        if unknown:
            raise ConfigError(f"{where}: unknown field(s) {sorted(unknown)}")
        # every field typed as declared (a list where a state name belongs is named, not a TypeError)
        hints = typing.get_type_hints(SkillEntry)
        skill = SkillEntry(**{key: check_value(hints[key], value, f"{where}.{key}") for key, value in entry.items()})
        _validate_planning_fields(skill, f"{where} ({skill.id})")
        if skill.id in library:
            raise ConfigError(f"{where}: duplicate skill id {skill.id!r}")
        library[skill.id] = skill
    return library


def _validate_planning_fields(skill: SkillEntry, where: str) -> None:
    """Gripper states must be known and required names must be declared parameters."""
    if not isinstance(skill.parameters, dict):
        raise ConfigError(f"{where}.parameters: must be a mapping")
    if not isinstance(skill.gripper_before, list) or not skill.gripper_before:
        raise ConfigError(f"{where}.gripper_before: must be a non-empty list of gripper states")
    for state in skill.gripper_before:
        if state not in GRIPPER_STATES:
            raise ConfigError(f"{where}.gripper_before: unknown gripper state {state!r} "
                              f"(known: {list(GRIPPER_STATES)})")
    if skill.gripper_after is not None and skill.gripper_after not in GRIPPER_STATES:
        raise ConfigError(f"{where}.gripper_after: unknown gripper state {skill.gripper_after!r} "
                          f"(known: {list(GRIPPER_STATES)})")
    if not isinstance(skill.required, list):
        raise ConfigError(f"{where}.required: must be a list of parameter names")
    _check_declared(skill.required, skill, f"{where}.required")
    if not isinstance(skill.required_one_of, list):
        raise ConfigError(f"{where}.required_one_of: must be a list of lists of parameter names")
    for group_index, group in enumerate(skill.required_one_of):
        if not isinstance(group, list) or not group:
            raise ConfigError(f"{where}.required_one_of[{group_index}]: must be a non-empty list of parameter names")
        _check_declared(group, skill, f"{where}.required_one_of[{group_index}]")


def _check_declared(names: list[Any], skill: SkillEntry, where: str) -> None:
    for name in names:
        if name not in skill.parameters:
            raise ConfigError(f"{where}: {name!r} is not a parameter of the skill "
                              f"(parameters: {list(skill.parameters)})")


def open_primitive(world, retreat_m: float = 0.05, max_steps: int = 30) -> int:
    """Open (release): open the gripper fully, then retreat along -tool z. Returns steps used."""
    gripper = world.config.robot.gripper
    control = world.config.robot.control
    steps = 0
    while world.robot.target_gripper_width_m() < gripper.width_max_m - 1e-9 and steps < max_steps:
        world.step(np.array([0, 0, 0, 0, 0, 0, control.max_gripper_delta_m]))
        steps += 1
    remaining_m = retreat_m
    while remaining_m > 1e-9 and steps < max_steps:
        delta_m = min(control.max_translation_m, remaining_m)
        world.step(np.array([0, 0, -delta_m, 0, 0, 0, 0]))
        remaining_m -= delta_m
        steps += 1
    return steps
