"""Test helper: a loaded skill config reduced to the block-only set-up its test was written for."""

from sim_bridge.skill_envs import families
from sim_bridge.skill_envs.base import SkillConfig


def without_families(config: SkillConfig, *also: str) -> SkillConfig:
    """Drop the config's ``family_weight_*`` keys (and the extra keys named in ``also``), in place; returns it.

    The committed skill_training.yaml switches families on for some skills; tests of the block set-up strip them.
    """
    for key in [k for k in config.extra if k.startswith(families.FAMILY_KEY_PREFIX) or k in also]:
        del config.extra[key]
    return config
