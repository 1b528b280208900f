"""Scene objects as the skill envs see them, and skill envs bound to the task's live world."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from sim_bridge.skill_envs import families, skill_env_classes
from sim_bridge.skill_envs.base import SkillConfig, SkillEnv


# ---- scene objects as the skill envs see them ------------------------------------------------------------
class CupTarget(families.CupBody):
    """The PB cup as a 'block' for the skill envs (families.CupBody's geometry). Not a families.CupTarget: the
    family envs' rules (the ball must stay in) are not applied to the pre-v2 skills bound to the task."""


class LidHandleTarget:
    """The OP lid knob (a link fixed to the lid) as a 'block': its link pose, its size; velocity is the box's
    base velocity (zero: the box is fixed), as the grasp observation reads the body's base velocity."""

    def __init__(self, box: Any) -> None:
        self.box = box
        self.size_m = tuple(box.spec.handle_size_m)
        self.body_id = box.body_id

    def pose(self, world: Any) -> np.ndarray:
        return self.box.handle_pose(world)

    def position(self, world: Any) -> np.ndarray:
        return self.pose(world)[:3, 3]

    def bottom_z_m(self, world: Any) -> float:
        return float(self.position(world)[2] - self.size_m[2] / 2)


# ---- skill envs bound to the task's world -----------------------------------------------------------------
Binder = Callable[[SkillEnv], None]


def bound_skill_env(skill: str, world: Any, binder: Binder, config: SkillConfig | None = None,
                    yaw_period_rad: float = math.pi / 2) -> SkillEnv:
    """The skill's env class on an existing world: `reset` binds (``binder(env)``) instead of rebuilding.

    The subclass keeps the world (``rebuilds_scene = False``) and its ``_setup_scene`` is the binder
    (SkillEnv.__init__ resets once, which is where the binding happens); for grasp it also sets the
    object's yaw symmetry.
    """
    classes = skill_env_classes()
    if skill not in classes:
        raise ValueError(f"unknown learned skill {skill!r}; learned skills: {sorted(classes)}")
    base = classes[skill]

    class Bound(base):  # type: ignore[misc, valid-type]
        rebuilds_scene = False

        def __init__(self) -> None:
            self._binder = binder
            self.yaw_symmetry_rad = yaw_period_rad  # read by GraspEnv only (the cup: 30 deg)
            super().__init__(force_penalty=(config.force_penalty if config else True), world=world, config=config)

        def _setup_scene(self, options: dict) -> None:
            self._binder(self)

    Bound.__name__ = f"Bound{base.__name__}"
    return Bound()

