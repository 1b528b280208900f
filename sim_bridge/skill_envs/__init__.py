"""Gymnasium environments of the learned atomic skills (ROS-free; built on sim_bridge.world)."""

from __future__ import annotations

from sim_bridge.skill_envs.base import SkillEnv


def skill_env_classes() -> dict[str, type[SkillEnv]]:
    from sim_bridge.skill_envs.grasp import GraspEnv
    from sim_bridge.skill_envs.holding import LateralMoveEnv, MoveEnv, RotateEnv
    from sim_bridge.skill_envs.horizontal_pull import HorizontalPullEnv
    from sim_bridge.skill_envs.lid_open import LidOpenEnv

    return {"grasp": GraspEnv, "rotate": RotateEnv, "move": MoveEnv, "lateral_move": LateralMoveEnv,
            "horizontal_pull": HorizontalPullEnv, "open_lid": LidOpenEnv}


def make_skill_env(skill: str, force_penalty: bool = True, family: str | None = None,
                   library: bool = True) -> SkillEnv:
    """A skill's env as the library runs it (every family it serves), or for training one of its policies:
    the base policy (``library=False``) or a family expert (``family``; base.load_skill_config)."""
    from sim_bridge.skill_envs.base import load_skill_config

    classes = skill_env_classes()
    if skill not in classes:
        raise ValueError(f"unknown skill {skill!r}; learned skills: {sorted(classes)}")
    return classes[skill](force_penalty=force_penalty,
                          config=load_skill_config(skill, force_penalty, family=family, library=library))
