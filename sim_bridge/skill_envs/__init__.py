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


def make_skill_env(skill: str, force_penalty: bool = True) -> SkillEnv:
    classes = skill_env_classes()
    if skill not in classes:
        raise ValueError(f"unknown skill {skill!r}; learned skills: {sorted(classes)}")
    return classes[skill](force_penalty=force_penalty)
