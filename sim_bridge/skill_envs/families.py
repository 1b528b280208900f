"""Object families of the skill envs (Skills v2 item 6): block, knob, handle, cup.

Opt-in per skill through ``family_weight_<family>`` keys in config/skill_training.yaml (positive numbers,
relative weights; a skill entry without any such key keeps its block-only behaviour and its observation
size). The scenes come from the task configs (config/tasks/OP.yaml: the lidded box and its knob,
CP.yaml: the drawer cabinet and its stem handle, PB.yaml: the cup with its ball), so a skill trained on a
family sees the geometry and randomization of the task that uses it.

Each family's object is wrapped in a *target* with the interface the skill envs read from ``env.block``
(``body_id``, ``size_m``, ``pose``, ``position``, ``bottom_z_m``), as the executor's bound envs do
(vtdp_ros/skills/executor/targets.py): knob = the lid's knob link, handle = the drawer's stem, cup = the cup's
centre at half height on its axis.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
import pybullet as p

from sim_bridge import objects
from sim_bridge.config import ConfigError

FAMILIES = ("block", "knob", "handle", "cup")
FAMILY_KEY_PREFIX = "family_weight_"
# Grasp families whose object cannot be lifted: the knob is fixed to a hinged lid, the stem to a drawer.
FIXED_FAMILIES = ("knob", "handle")
# The yaw about z under which each family's object looks the same to a top-down pinch: a square block or
# knob 90 deg, the stem 180 deg (pinched across its 2 cm side only), the 12-sided cup 30 deg.
YAW_SYMMETRY_RAD = {"block": math.pi / 2, "knob": math.pi / 2, "handle": math.pi, "cup": 2 * math.pi / 12}


def family_weights(extra: dict[str, Any], where: str = "skill_training.yaml") -> dict[str, float] | None:
    """The normalized family weights of a skill's ``family_weight_<family>`` keys, None if it has none."""
    weights: dict[str, float] = {}
    for key, value in extra.items():
        if not key.startswith(FAMILY_KEY_PREFIX):
            continue
        family = key[len(FAMILY_KEY_PREFIX):]
        if family not in FAMILIES:
            raise ConfigError(f"{where}: {key}: unknown object family {family!r} (known: {list(FAMILIES)})")
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not value > 0:
            raise ConfigError(f"{where}: {key}: expected a positive weight, got {value!r}")
        weights[family] = float(value)
    if not weights:
        return None
    total = sum(weights.values())
    return {family: weights[family] / total for family in FAMILIES if family in weights}


def check_families(weights: dict[str, float] | None, allowed: tuple[str, ...], skill: str) -> None:
    """A skill env supports only some families (Move carries a block or a cup, never a fixed knob)."""
    if weights is None:
        return
    bad = sorted(set(weights) - set(allowed))
    if bad:
        raise ConfigError(f"skill_training.yaml: skills.{skill}: families {bad} are not supported by this skill "
                          f"(supported: {list(allowed)})")


def draw_family(rng: np.random.Generator, weights: dict[str, float]) -> str:
    names = list(weights)
    return str(names[int(rng.choice(len(names), p=np.asarray([weights[n] for n in names])))])


def one_hot(family: str) -> np.ndarray:
    """The family as a one-hot vector over FAMILIES (appended to a family-mode observation)."""
    if family not in FAMILIES:
        raise ValueError(f"unknown object family {family!r} (known: {list(FAMILIES)})")
    vector = np.zeros(len(FAMILIES))
    vector[FAMILIES.index(family)] = 1.0
    return vector


def family_of_observation(observation: np.ndarray) -> str:
    """The family a family-mode observation names: its one-hot over FAMILIES sits just before the last entry
    (every skill env's observation ends with [..., task terms, one-hot, step fraction]; SkillEnv._observation).
    An observation without a valid one-hot there is an error, never a guess."""
    vector = np.asarray(observation, dtype=float)
    if vector.ndim != 1 or vector.size < len(FAMILIES) + 1:
        raise ValueError(f"expected one flat skill observation, got shape {vector.shape}")
    hot = vector[-1 - len(FAMILIES):-1]
    if not (np.all((hot == 0.0) | (hot == 1.0)) and hot.sum() == 1.0):
        raise ValueError(f"observation entries {-1 - len(FAMILIES)}..-2 are not a family one-hot: {hot.tolist()}")
    return FAMILIES[int(np.argmax(hot))]


@functools.cache
def task_config(name: str) -> Any:
    from sim_bridge.tasks.config import load_task_config

    return load_task_config(name)


def _sample(rng: np.random.Generator, value: Any) -> float:
    """A task-config Range (low == high: fixed) drawn uniformly."""
    return float(rng.uniform(value.low, value.high)) if value.high > value.low else float(value.low)


# ---- targets ------------------------------------------------------------------------------------------
class KnobTarget:
    """The OP lid's knob (a link fixed to the hinged lid) as the skill's object."""

    family = "knob"

    def __init__(self, box: objects.LidBox) -> None:
        self.box = box
        self.size_m = tuple(box.spec.handle_size_m)
        self.body_id = box.body_id
        self.link = box.handle_link

    def pose(self, world: Any) -> np.ndarray:
        return self.box.handle_pose(world)

    def position(self, world: Any) -> np.ndarray:
        return self.pose(world)[:3, 3]

    def bottom_z_m(self, world: Any) -> float:
        return float(self.position(world)[2] - self.size_m[2] / 2)

    def articulation(self, world: Any) -> float:
        """Lid angle (rad): the knob moves only with the lid."""
        return self.box.lid_angle_rad(world)


class HandleTarget:
    """The CP drawer's pull stem (pinched across its y side; its cap lies beyond it along the stem's -x)."""

    family = "handle"

    def __init__(self, cabinet: objects.DrawerCabinet) -> None:
        self.cabinet = cabinet
        self.size_m = tuple(cabinet.spec.handle_size_m)
        self.body_id = cabinet.body_id
        self.link = cabinet.handle_link

    def pose(self, world: Any) -> np.ndarray:
        return self.cabinet.handle_pose(world)

    def position(self, world: Any) -> np.ndarray:
        return self.pose(world)[:3, 3]

    def bottom_z_m(self, world: Any) -> float:
        return float(self.position(world)[2] - self.size_m[2] / 2)

    def articulation(self, world: Any) -> float:
        """Drawer opening (m)."""
        return self.cabinet.opening_m(world)


class CupBody:
    """The PB cup's geometry as a 'block': centre at half height on its axis, bounding-box size. The executor's
    CupTarget is this; the family envs use :class:`CupTarget`, which adds the family rules (ball, pinch height)."""

    def __init__(self, cup: objects.CupWithBall) -> None:
        self.cup = cup
        outer = cup.spec.inner_radius_m + cup.spec.wall_m
        self.size_m = (2 * outer, 2 * outer, cup.spec.height_m)
        self.body_id = cup.cup_id

    def pose(self, world: Any) -> np.ndarray:
        pose = self.cup.pose(world).copy()
        pose[:3, 3] += pose[:3, 2] * self.cup.spec.height_m / 2
        return pose

    def position(self, world: Any) -> np.ndarray:
        return self.pose(world)[:3, 3]

    def bottom_z_m(self, world: Any) -> float:
        pose = self.pose(world)
        axis_z = abs(pose[2, 2])
        radius = self.size_m[0] / 2
        return float(pose[2, 3] - axis_z * self.cup.spec.height_m / 2 - radius * math.sqrt(max(0.0, 1 - axis_z ** 2)))


class CupTarget(CupBody):
    """The PB cup in the Grasp / Move / Rotate family envs: its ball must stay in."""

    family = "cup"

    def ball_in_cup(self, world: Any) -> bool:
        return self.cup.ball_in_cup(world)

    def grasp_height_m(self) -> float:
        """Where the pads pinch the cup above its bottom (as the PB reference: 0.6 of its height)."""
        return 0.6 * self.cup.spec.height_m


# ---- scenes -------------------------------------------------------------------------------------------
def add_knob_scene(world: Any, rng: np.random.Generator, lid_angle_rad: float = 0.0) -> KnobTarget:
    """The OP lidded box (OP.yaml geometry, lid mass, hinge friction and placement), lid closed."""
    import dataclasses

    cfg = task_config("OP").box
    spec = dataclasses.replace(cfg.geometry, lid_mass_kg=_sample(rng, cfg.lid_mass_kg),
                               hinge_friction_nm=_sample(rng, cfg.hinge_friction_nm))
    placement = cfg.placement
    box = objects.add_lid_box(world, spec, (_sample(rng, placement.x_m), _sample(rng, placement.y_m)),
                              _sample(rng, placement.yaw_rad), lid_angle_rad=lid_angle_rad)
    return KnobTarget(box)


def add_handle_scene(world: Any, rng: np.random.Generator) -> HandleTarget:
    """The CP drawer cabinet (CP.yaml geometry, runner friction, drawer mass and placement), drawer closed."""
    import dataclasses

    cfg = task_config("CP").cabinet
    spec = dataclasses.replace(cfg.geometry, slide_friction_n=_sample(rng, cfg.slide_friction_n),
                               drawer_mass_kg=_sample(rng, cfg.drawer_mass_kg))
    placement = cfg.placement
    cabinet = objects.add_drawer_cabinet(world, spec, (_sample(rng, placement.x_m), _sample(rng, placement.y_m)),
                                         _sample(rng, placement.yaw_rad))
    return HandleTarget(cabinet)


def add_cup_scene(world: Any, rng: np.random.Generator, xy_m: tuple[float, float] | None = None) -> CupTarget:
    """The PB cup with its ball (PB.yaml geometry, masses, friction, placement unless xy_m is given)."""
    import dataclasses

    cfg = task_config("PB").cup
    spec = dataclasses.replace(cfg.geometry, mass_kg=_sample(rng, cfg.mass_kg), friction=_sample(rng, cfg.friction),
                               ball_mass_kg=_sample(rng, cfg.ball_mass_kg))
    placement = cfg.placement
    if xy_m is None:
        xy_m = (_sample(rng, placement.x_m), _sample(rng, placement.y_m))
    cup = objects.add_cup_with_ball(world, spec, xy_m, _sample(rng, placement.yaw_rad))
    # let the ball settle in the cup before the skill starts
    for _ in range(20):
        p.stepSimulation(physicsClientId=world.client)
    return CupTarget(cup)


def grasp_yaw_rad(target: Any, world: Any) -> float:
    """The gripper yaw that pinches the target across its pinched side (privileged: for solvers and set-ups)."""
    from sim_bridge.transforms import wrap_symmetric

    if isinstance(target, HandleTarget):
        base = target.cabinet.base_pose(world)
        return float(np.arctan2(base[1, 0], base[0, 0]))
    if isinstance(target, KnobTarget):
        base = target.box.base_pose(world)
        return float(np.arctan2(base[1, 0], base[0, 0]))
    pose = target.pose(world)
    period = YAW_SYMMETRY_RAD["cup" if isinstance(target, CupTarget) else "block"]
    return float(wrap_symmetric(np.arctan2(pose[1, 0], pose[0, 0]), period))


def robot_force_on_body_n(world: Any, body: int, links: tuple[int, ...] | None = None) -> np.ndarray:
    """Net force vector (N, base frame) of every robot link on ``body`` (optionally only its ``links``).

    Normal + both friction directions of every contact point of the last physics substep. An ideal pinch has
    a net force near zero (the pads' normals cancel); pushing the knob down or the drawer in shows up here.
    """
    total = np.zeros(3)
    for contact in p.getContactPoints(world.robot.body_id, body, physicsClientId=world.client):
        if links is not None and contact[4] not in links:
            continue
        # PyBullet: the normal on B points towards A; the force on B is minus (normal + friction) (checked on a
        # lifted block: the friction sum then carries its weight upwards).
        total -= (np.asarray(contact[7]) * contact[9] + np.asarray(contact[11]) * contact[10]
                  + np.asarray(contact[13]) * contact[12])
    return total


def robot_touches_link(world: Any, body: int, link: int) -> bool:
    return bool(p.getContactPoints(world.robot.body_id, body, linkIndexB=link, physicsClientId=world.client))
