"""The skill knowledge base (config/skills.yaml), loaded and validated; the Open primitive."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from sim_bridge.config import ConfigError, config_dir, load_yaml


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


def load_skill_library(path: Path | None = None) -> dict[str, SkillEntry]:
    path = path or config_dir() / "skills.yaml"
    data = load_yaml(path)
    entries = data.get("skills")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path}: 'skills' must be a non-empty list")
    library = {}
    fields = {f.name for f in dataclasses.fields(SkillEntry)}
    for index, entry in enumerate(entries):
        where = f"{path.name}: skills[{index}]"
        if not isinstance(entry, dict):
            raise ConfigError(f"{where}: must be a mapping")
        missing = fields - set(entry)
        if missing:
            raise ConfigError(f"{where}: missing field(s) {sorted(missing)}")
        unknown = set(entry) - fields
        if unknown:
            raise ConfigError(f"{where}: unknown field(s) {sorted(unknown)}")
        skill = SkillEntry(**entry)
        if skill.id in library:
            raise ConfigError(f"{where}: duplicate skill id {skill.id!r}")
        library[skill.id] = skill
    return library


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
