"""Test helpers for skill configs: a loaded config reduced to the block-only set-up its test was written for, and
a copy of config/ with one skill's entry changed (selected through VTDP_CONFIG_DIR)."""

from pathlib import Path
from typing import Any

import yaml

from sim_bridge.skill_envs import families
from sim_bridge.skill_envs.base import SkillConfig

REPO = Path(__file__).resolve().parents[1]


def without_families(config: SkillConfig, *also: str) -> SkillConfig:
    """Drop the config's ``family_weight_*`` keys (and the extra keys named in ``also``), in place; returns it.

    The committed skill_training.yaml switches families on for some skills; tests of the block set-up strip them.
    """
    for key in [k for k in config.extra if k.startswith(families.FAMILY_KEY_PREFIX) or k in also
                or k == "family_experts"]:
        del config.extra[key]
    return config


def config_copy_with(tmp_path: Path, monkeypatch: Any, skill: str, randomization: dict | None = None,
                     **entries: Any) -> Path:
    """Copy config/ to ``tmp_path``/config, update ``skills.<skill>`` with ``entries`` (and merge
    ``randomization`` into its randomization), and point VTDP_CONFIG_DIR at the copy; returns the copy."""
    import shutil

    copy = tmp_path / "config"
    shutil.copytree(REPO / "config", copy)
    path = copy / "skill_training.yaml"
    training = yaml.safe_load(path.read_text())
    entry = training["skills"][skill]
    entry.update(entries)
    if randomization:
        entry.setdefault("randomization", {}).update(randomization)
    path.write_text(yaml.safe_dump(training))
    monkeypatch.setenv("VTDP_CONFIG_DIR", str(copy))
    return copy


# The committed Rotate (about the pinch axis, 3 of 4 cup starts from recorded PB hand-overs, light set-up grips,
# tilted starts, close-only gripper) adds these keys to the hand-made set-up about tool x that the Rotate coverage
# tests were written for; those tests start from the set-up without them (each key has its own tests).
ROTATE_HANDOVER_KEYS = ("start_bank", "start_bank_share", "gripper_close_only", "cup_max_slide_m", "tilt_observation",
                        "start_tilt_fraction")
ROTATE_HANDOVER_RANDOMIZATION = ("cup_grip_n", "cup_xy_m", "cup_lift_m", "start_tilt_ranges_rad")


def rotate_setup_config() -> SkillConfig:
    """The committed Rotate config reduced to the hand-made set-up about tool x (block + cup, 1:1, 50 steps)."""
    from sim_bridge.skill_envs.base import load_skill_config

    config = load_skill_config("rotate")
    for key in ROTATE_HANDOVER_KEYS:
        config.extra.pop(key, None)
    for key in ROTATE_HANDOVER_RANDOMIZATION:
        config.randomization.pop(key, None)
    config.extra["family_weight_cup"] = 1.0
    config.action_axes = ["arx", "ac"]
    config.max_steps = 50
    return config
