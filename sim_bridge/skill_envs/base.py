"""Common machinery of the skill environments: the world, action mapping, forces, episode bookkeeping.

Each skill env is a gymnasium.Env over one SimWorld with full-state observations (robot state, object
state, per-pad normal and shear forces, goal parameters). The policy acts on the skill's active axes
of the paper's 7-D TCP command (`action_axes` in config/skill_training.yaml), scaled from [-1, 1] to
the per-step bounds; the other axes are held at zero.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
import pybullet as p

from sim_bridge import validation
from sim_bridge.config import ConfigError, config_dir, load_yaml
from sim_bridge.contacts import ContactAccounting, ForceStatistics
from sim_bridge.robot import ACTION_NAMES
from sim_bridge.skill_envs import rewards
from sim_bridge.transforms import tcp_down_rotation
from sim_bridge.world import SimWorld


@dataclasses.dataclass
class SkillConfig:
    name: str
    max_steps: int
    action_axes: list[str]
    reward: dict[str, float]
    randomization: dict[str, Any]
    contact_threshold_n: float
    force_penalty: bool
    extra: dict[str, Any]
    sac: dict[str, Any]
    total_steps: int
    checkpoint_every_steps: int
    eval_episodes: int


def load_skill_config(skill: str, force_penalty: bool = True, family: str | None = None,
                      library: bool = True) -> SkillConfig:
    """One skill's training set-up from config/skill_training.yaml (errors name the key).

    Family experts (skill key ``family_experts: [cup]``): those families are served by a policy of their own,
    trained on that family alone, beside the skill's base policy (the other families). ``family`` selects an
    expert's set-up (its family only); ``library=False`` the base policy's (the experts' families left out);
    the default, the library's: every family the skill serves, as evaluation and the executor see it.
    """
    data = load_yaml(config_dir() / "skill_training.yaml")
    w = "skill_training.yaml"
    skills = validation.mapping(data.get("skills", {}), f"{w}: skills")
    if skill not in skills:
        raise ValueError(f"unknown skill {skill!r}; known skills: {sorted(skills)}")
    defaults = validation.mapping(validation.require_key(data, "defaults", w), f"{w}: defaults")
    entry = validation.mapping(skills[skill], f"{w}: skills.{skill}")
    _check_training_values(defaults, entry, f"{w}: skills.{skill}")
    bad_axes = [a for a in entry.get("action_axes", []) if a not in ACTION_NAMES]
    if bad_axes:
        raise ValueError(f"skill_training.yaml: skills.{skill}.action_axes has unknown axes {bad_axes}")
    reward = {**defaults["reward"], **entry.pop("reward", {})}
    randomization = {**defaults["randomization"], **entry.pop("randomization", {})}
    # a skill's own SAC settings (e.g. a longer-horizon gamma) override the defaults key by key
    sac = {**defaults["sac"], **entry.pop("sac", {})}
    # and its own training length and checkpoint period (a recipe that selects among close checkpoints)
    total_steps = int(entry.pop("total_steps", defaults["total_steps"]))
    checkpoint_every_steps = int(entry.pop("checkpoint_every_steps", defaults["checkpoint_every_steps"]))
    select_families(entry, f"{w}: skills.{skill}", family, library)
    return SkillConfig(
        name=skill, max_steps=int(entry.pop("max_steps")), action_axes=list(entry.pop("action_axes")),
        reward=reward, randomization=randomization, contact_threshold_n=float(defaults["contact_threshold_n"]),
        force_penalty=force_penalty, extra=entry, sac=sac,
        total_steps=total_steps, checkpoint_every_steps=checkpoint_every_steps,
        eval_episodes=int(defaults["eval_episodes"]))


# The family-expert keys of a skill entry (select_families reads them; they are not numeric skill settings).
FAMILY_EXPERT_KEYS = ("family_experts", "base_observes_family", "expert_settings")


def family_experts(extra: dict[str, Any]) -> list[str]:
    """The families a skill serves with a policy of their own (``family_experts``), [] if none."""
    return list(extra.get("family_experts", []))


def select_families(entry: dict[str, Any], where: str, family: str | None, library: bool) -> None:
    """Rewrite ``entry``'s family_weight_* keys for one role: an expert (``family``), the base policy
    (``library=False``: the experts' families removed) or the library (all of them, unchanged).

    Why experts: SAC on Grasp's block + knob + cup diverged with the automatic temperature, and with it fixed (or
    a lower target entropy) learned the cup (0.90-0.97) and lost the knob (0.00-0.03) in every run, while block +
    knob alone reach 0.98 on the knob and the cup alone trains stably: the families compete for one network.
    """
    from sim_bridge.skill_envs import families

    experts = entry.get("family_experts", [])
    if not isinstance(experts, list) or not all(isinstance(name, str) for name in experts):
        raise ConfigError(f"{where}.family_experts: expected a list of family names, got {experts!r}")
    prefix = families.FAMILY_KEY_PREFIX
    for name in experts:
        if name not in families.FAMILIES:
            raise ConfigError(f"{where}.family_experts: unknown object family {name!r} "
                              f"(known: {list(families.FAMILIES)})")
        if f"{prefix}{name}" not in entry:
            raise ConfigError(f"{where}.family_experts: {name!r} needs its {prefix}{name} key (its weight in the "
                              "library's evaluation)")
    base = [key[len(prefix):] for key in entry if key.startswith(prefix) and key[len(prefix):] not in experts]
    observes_family = _base_observes_family(entry, where, base, experts)
    if experts and not base:
        raise ConfigError(f"{where}.family_experts: every family is an expert; the base policy needs one of its own")
    settings = entry.pop("expert_settings", {})
    if not isinstance(settings, dict) or set(settings) - set(experts):
        raise ConfigError(f"{where}.expert_settings: expected a mapping from the family experts {experts} to "
                          f"their own skill settings, got {settings!r}")
    for name, own in settings.items():
        if not isinstance(own, dict):
            raise ConfigError(f"{where}.expert_settings.{name}: expected a mapping of skill settings, got {own!r}")
        for key, value in own.items():
            if key.startswith(prefix) or key in FAMILY_EXPERT_KEYS:
                raise ConfigError(f"{where}.expert_settings.{name}.{key}: families are not an expert's setting")
            if key == "start_bank":   # a recorded hand-over bank (a file path), as the skill key
                if not isinstance(value, str) or not value.strip():
                    raise ConfigError(f"{where}.expert_settings.{name}.start_bank: expected a file path, got {value!r}")
                continue
            validation.number(value, f"{where}.expert_settings.{name}.{key}", ge=0)
    if family is not None:
        if family not in experts:
            raise ValueError(f"{where}: object family {family!r} has no expert policy "
                             f"(family_experts: {experts})")
        for key in [key for key in entry if key.startswith(prefix)]:
            del entry[key]
        entry[f"{prefix}{family}"] = 1.0
        entry["expert_family"] = family
        # the expert's own recipe (e.g. solver demos where the base policy trained without): its keys win
        entry.update(settings.get(family, {}))
    elif not library:
        for name in experts:
            del entry[f"{prefix}{name}"]
        if not observes_family:
            # a base trained before families (Move): the default block-only set-up, no one-hot in its observation
            del entry[f"{prefix}block"]


def _base_observes_family(entry: dict[str, Any], where: str, base_families: list[str], experts: list[str]) -> bool:
    """Skill key ``base_observes_family`` (default 1): 0 for a base policy trained in the default block-only
    set-up, before families existed (the committed Move). Its family (``base_families``: the families not served
    by an expert) must then be the block alone; the library serves it the observation without the family one-hot
    (checkpoints.FamilyExpertPolicy)."""
    value = entry.get("base_observes_family", 1)
    if value not in (0, 1) or isinstance(value, float) and not value.is_integer():
        raise ConfigError(f"{where}.base_observes_family: expected 0 or 1, got {value!r}")
    if value == 0 and (sorted(base_families) != ["block"] or not experts):
        raise ConfigError(f"{where}.base_observes_family: 0 needs family experts and the block as the base "
                          f"policy's only family, got base families {sorted(base_families)}")
    return bool(value)


def _check_training_values(defaults: dict[str, Any], entry: dict[str, Any], where: str) -> None:
    """Types and ranges of the values a skill env and SAC read (errors name file and key path)."""
    d = "skill_training.yaml: defaults"
    for key in ("total_steps", "checkpoint_every_steps", "eval_episodes"):
        validation.integer(validation.require_key(defaults, key, d), f"{d}.{key}", gt=0)
    for key in ("total_steps", "checkpoint_every_steps"):  # a skill may set its own
        if key in entry:
            validation.integer(entry[key], f"{where}.{key}", gt=0)
    validation.number(validation.require_key(defaults, "contact_threshold_n", d), f"{d}.contact_threshold_n", gt=0)
    validation.mapping(validation.require_key(defaults, "sac", d), f"{d}.sac")
    validation.integer(validation.require_key(entry, "max_steps", where), f"{where}.max_steps", gt=0)
    validation.string_list(validation.require_key(entry, "action_axes", where), f"{where}.action_axes",
                           allow_empty=False)
    unknown_sac = sorted(set(validation.mapping(entry.get("sac", {}), f"{where}.sac")) - set(defaults["sac"]))
    if unknown_sac:
        raise validation.ConfigError(f"{where}.sac: unknown SAC settings {unknown_sac} "
                                     f"(known: {sorted(defaults['sac'])})")
    if entry.get("sac", {}).get("gamma") is not None:
        validation.number(entry["sac"]["gamma"], f"{where}.sac.gamma", gt=0, lt=1)
    if "start_bank" in entry:   # a recorded hand-over bank (sim_bridge/skill_envs/handovers.py): a file path
        if not isinstance(entry["start_bank"], str) or not entry["start_bank"].strip():
            raise validation.ConfigError(f"{where}.start_bank: expected a file path, got {entry['start_bank']!r}")
    if entry.get("start_bank_share") is not None:   # a share of the held starts drawn from the bank
        validation.number(entry["start_bank_share"], f"{where}.start_bank_share", gt=0, le=1)
    for key, value in entry.items():
        if key not in ("max_steps", "action_axes", "reward", "randomization", "sac", "start_bank",
                       *FAMILY_EXPERT_KEYS):
            # the skill's own settings (target_lift_m, hold_steps, success_radius_m, ...): positive numbers
            validation.number(value, f"{where}.{key}", gt=0)
    for section, at in ((validation.require_key(defaults, "reward", d), f"{d}.reward"),
                        (entry.get("reward", {}), f"{where}.reward")):
        for key, value in validation.mapping(section, at).items():
            validation.number(value, f"{at}.{key}")
    for section, at in ((validation.require_key(defaults, "randomization", d), f"{d}.randomization"),
                        (entry.get("randomization", {}), f"{where}.randomization")):
        for key, value in validation.mapping(section, at).items():
            if key.endswith("_range_weights"):   # one positive weight per range of the key it names
                ranges_key = key[: -len("_weights")] + "s_rad"
                ranges = section.get(ranges_key)
                if not isinstance(ranges, list):
                    raise validation.ConfigError(f"{at}.{key}: needs {at}.{ranges_key} (the ranges it weights)")
                for weight in validation.number_list(value, f"{at}.{key}", length=len(ranges)):
                    validation.number(weight, f"{at}.{key}[]", gt=0)
                continue
            _check_range(value, f"{at}.{key}")


def _check_range(value: Any, where: str) -> None:
    """A randomization range [low, high] (low <= high), or a list of such ranges (one per axis)."""
    if isinstance(value, (list, tuple)) and value and all(isinstance(item, (list, tuple)) for item in value):
        for i, item in enumerate(value):
            _check_range(item, f"{where}[{i}]")
        return
    low, high = validation.number_list(value, where, length=2)
    if low > high:
        raise validation.ConfigError(f"{where}: expected [low, high] with low <= high, got {value}")


def uniform(rng: np.random.Generator, bounds: list[float]) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


def start_offset(rng: np.random.Generator, randomization: dict[str, Any], heading_rad: float = 0.0) -> np.ndarray:
    """A learned-reach start: distance start_distance_m from the target, elevation start_elevation_rad above
    the horizontal, azimuth heading_rad + start_azimuth_rad about base z (m, base frame)."""
    distance_m = uniform(rng, randomization["start_distance_m"])
    elevation = uniform(rng, randomization["start_elevation_rad"])
    azimuth = heading_rad + uniform(rng, randomization["start_azimuth_rad"])
    return distance_m * np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                                  np.sin(elevation)])


class SkillEnv(gym.Env):
    """Base class; subclasses implement _setup_scene, _observe_task, _evaluate."""

    metadata = {"render_modes": []}
    skill_name = "base"
    # False: reset keeps the world as it is and _setup_scene binds to objects already there (the executor
    # runs a skill inside a task scene this way).
    rebuilds_scene = True
    # The family of the object the skill acts on (evaluation reports success per family).
    object_family = "block"

    def __init__(self, force_penalty: bool = True, world: SimWorld | None = None,
                 config: SkillConfig | None = None) -> None:
        super().__init__()
        self.config = config or load_skill_config(self.skill_name, force_penalty)
        self.world = world or SimWorld(seed=0)
        self._owns_world = world is None
        self.axis_index = [ACTION_NAMES.index(a) for a in self.config.action_axes]
        control = self.world.config.robot.control
        bounds = {"ax": control.max_translation_m, "ay": control.max_translation_m, "az": control.max_translation_m,
                  "arx": control.max_rotation_rad, "ary": control.max_rotation_rad, "arz": control.max_rotation_rad,
                  "ac": control.max_gripper_delta_m}
        self.action_scale = np.array([bounds[a] for a in self.config.action_axes])
        self._hand_links: list[int] | None = None
        slow_zone = self.config.extra.get("slow_zone_m")
        self._slow_zone_m = float(slow_zone) if slow_zone is not None else None
        self._slow_scale = np.array([float(self.config.extra.get("slow_translation_scale", 1.0))
                                     if a in ("ax", "ay", "az") else 1.0 for a in self.config.action_axes])
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(len(self.axis_index),), dtype=np.float32)
        self.steps = 0
        self.success_streak = 0
        self.goal: dict[str, Any] = {}
        self.forces: dict[str, tuple[float, np.ndarray, float]] = {}
        self.episode_contact_forces_n: list[float] = []
        self.episode_force_stats = ForceStatistics()  # whole-hand forces (sim_bridge.contacts)
        self.protective_stopped = False
        observation, _ = self.reset(seed=0)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=observation.shape, dtype=np.float32)

    # ---- helpers for subclasses ----------------------------------------------------------------
    @property
    def rng(self) -> np.random.Generator:
        return self.np_random

    def command(self, action: np.ndarray) -> np.ndarray:
        """[-1, 1]^k policy output -> the 7-D TCP command (inactive axes zero).

        Optional proximity speed scaling (skill keys ``slow_zone_m`` + ``slow_translation_scale``, off when
        absent): within ``slow_zone_m`` of any other body the translation bound shrinks by the scale, like a
        UR's speed scaling near people and parts. Rigid finger links meeting a block at a full 1 cm step give
        68-180 N substep spikes against the 40 N crush limit; slower contact keeps exploration below it.
        """
        full = np.zeros(7)
        scale = self.action_scale
        if self._slow_zone_m is not None and self.hand_near_other_body(self._slow_zone_m):
            scale = scale * self._slow_scale
        full[self.axis_index] = np.clip(action, -1.0, 1.0) * scale
        if self.gripper_force_target_range_n() is not None:
            full[6] = self._force_target_width_delta_m(float(action[self.config.action_axes.index("ac")]))
        if self.config.extra.get("gripper_close_only"):
            # Opt-in (skill key): the grip may tighten, never open. A held skill that opens lowers its force
            # penalty until the object drops (a PB Rotate from light hand-over grips opened to 64 mm of a
            # 60 mm cup); releasing is the Open primitive's job.
            full[6] = min(full[6], 0.0)
        return full

    def gripper_force_target_range_n(self) -> tuple[float, float] | None:
        """Opt-in skill keys ``gripper_target_min_n`` + ``gripper_target_max_n``: the gripper axis asks for a mean
        pad normal force (GelSight-measured) in that range instead of a width step; None when off."""
        extra = self.config.extra
        if "gripper_target_max_n" not in extra:
            return None
        low_n, high_n = float(extra.get("gripper_target_min_n", 0.0)), float(extra["gripper_target_max_n"])
        if not high_n > low_n:
            raise ValueError(f"skill_training.yaml: skills.{self.skill_name}: gripper_target_min_n ({low_n}) must be "
                             f"below gripper_target_max_n ({high_n})")
        if "ac" not in self.config.action_axes:
            raise ValueError(f"skill_training.yaml: skills.{self.skill_name}: gripper_target_max_n needs the ac axis")
        return low_n, high_n

    def gripper_target_force_n(self, ac: float) -> float:
        """The mean pad force the gripper axis value ``ac`` in [-1, 1] asks for (force-target mode)."""
        low_n, high_n = self.gripper_force_target_range_n()
        return low_n + (float(np.clip(ac, -1.0, 1.0)) + 1.0) / 2.0 * (high_n - low_n)

    def gripper_action_for_force(self, target_n: float) -> float:
        """Inverse of :meth:`gripper_target_force_n` (clipped to the range): what a solver commands for a grip."""
        low_n, high_n = self.gripper_force_target_range_n()
        return float(np.clip(2.0 * (target_n - low_n) / (high_n - low_n) - 1.0, -1.0, 1.0))

    def _force_target_width_delta_m(self, ac: float) -> float:
        """Force-target mode: a proportional width step towards the asked pad force, at most the gripper's per-step
        bound. Why: with a width step clipped at 0 (``gripper_close_only``) half of the axis does nothing, and the
        SAC Rotate sat in that half (ac +0.15..+0.67 at every step of four traced pours), never tightening the 3-4 N
        hand-over grip that lets a tipping cup slip; a target force has no dead half and holds by itself."""
        error_n = self.gripper_target_force_n(ac) - float(np.mean(self.pad_normal_forces()))
        gain_m_per_n = float(self.config.extra.get("gripper_force_gain_m_per_n", 0.001))
        bound_m = self.action_scale[self.config.action_axes.index("ac")]
        return float(np.clip(-gain_m_per_n * error_n, -bound_m, bound_m))

    def hand_near_other_body(self, distance_m: float) -> bool:
        """Any link from the wrist out (wrists, flange, gripper body, fingers, pads) within ``distance_m`` of
        any other body (table, objects, fixtures); the base and upper arm stand on the table by design."""
        client, robot_id = self.world.client, self.world.robot.body_id
        if self._hand_links is None:
            names = [p.getJointInfo(robot_id, j, physicsClientId=client)[12].decode()
                     for j in range(p.getNumJoints(robot_id, physicsClientId=client))]
            self._hand_links = list(range(names.index("wrist_1_link"), len(names)))
        for body in range(p.getNumBodies(physicsClientId=client)):
            body_id = p.getBodyUniqueId(body, physicsClientId=client)
            if body_id == robot_id:
                continue
            for link in self._hand_links:
                if p.getClosestPoints(robot_id, body_id, distance_m, linkIndexA=link, physicsClientId=client):
                    return True
        return False

    def place_reach_start(self, target: np.ndarray, heading_rad: float = 0.0, yaw_rad: float = 0.0) -> None:
        """A learned-reach start pose (TCP down, rotated by ``yaw_rad`` about base z); with the skill key
        ``start_clearance_m`` set, poses whose arm or hand is closer than that to any body are drawn again (up to
        20 draws): a start touching the block is a protective stop at the first substep, not a reach."""
        r = self.config.randomization
        clearance_m = self.config.extra.get("start_clearance_m")
        for _ in range(20 if clearance_m else 1):
            self.place_tcp(target + start_offset(self.rng, r, heading_rad), yaw_rad)
            if not clearance_m or not self.hand_near_other_body(float(clearance_m)):
                return
        raise RuntimeError(f"no start pose {r['start_distance_m']} m from {target} keeps {clearance_m} m clear")

    def _from_start_bank(self) -> bool:
        """Opt-in (skill keys ``start_bank``, ``start_bank_share``): whether this start is a recorded hand-over
        (sim_bridge/skill_envs/handovers.py; the held cup for Rotate / Move, the pinched knob for open_lid). Drawn
        only when the key is set, so the random stream of a config without it is unchanged."""
        if "start_bank" not in self.config.extra:
            return False
        return bool(self.rng.uniform() < float(self.config.extra.get("start_bank_share", 1.0)))

    def read_forces(self) -> None:
        self.forces = self.world.tactile.read_forces()

    def pad_normal_forces(self) -> list[float]:
        return [self.forces[pad][0] for pad in self.world.robot.pad_names]

    def pad_shear_forces(self) -> list[float]:
        return [float(np.linalg.norm(self.forces[pad][1])) for pad in self.world.robot.pad_names]

    def pads_in_contact(self) -> list[bool]:
        return [f > self.config.contact_threshold_n for f in self.pad_normal_forces()]

    def grasped(self) -> bool:
        return all(self.pads_in_contact())

    def force_observation(self) -> np.ndarray:
        values = []
        for pad in self.world.robot.pad_names:
            normal, shear, torque = self.forces[pad]
            values += [normal / 5.0, shear[0] / 5.0, shear[1] / 5.0, torque * 20.0]
        return np.asarray(values)

    def robot_observation(self) -> np.ndarray:
        robot = self.world.robot
        tcp = robot.tcp_matrix()
        return np.concatenate([tcp[:3, 3], tcp[:3, 0], tcp[:3, 2],
                               [robot.gripper_width_m() * 10, robot.target_gripper_width_m() * 10]])

    def place_tcp(self, position: np.ndarray, yaw_rad: float = 0.0, width_m: float | None = None) -> None:
        """Reset the arm so the TCP is at `position`, pointing down, rotated by yaw about base z."""
        robot = self.world.robot
        target = np.eye(4)
        target[:3, :3] = tcp_down_rotation(yaw_rad)
        target[:3, 3] = position
        q, error_m = robot.move_tcp_to(target)
        if error_m > 0.003:
            raise RuntimeError(f"start pose unreachable (IK error {error_m:.4f} m) at {position}")
        robot.reset(q, self.world.config.robot.gripper.width_max_m if width_m is None else width_m)
        # A teleported arm is a fresh start (as an operator re-enabling the robot): a stop tripped while an
        # earlier set-up attempt squeezed is not this episode's.
        self.world.clear_protective_stop()

    def squeeze_to(self, width_m: float, settle_steps: int = 10) -> None:
        """Initial-state helper: close the compliant fingers to a commanded width and settle."""
        for _ in range(40):
            delta = width_m - self.world.robot.target_gripper_width_m()
            if abs(delta) < 1e-9:
                break
            self.world.step(np.array([0, 0, 0, 0, 0, 0, delta]))
        for _ in range(settle_steps):
            self.world.hold()

    # ---- gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if self.rebuilds_scene:
            self.world.reset(seed=int(self.np_random.integers(1 << 30)))
        self.steps = 0
        self.success_streak = 0
        self.episode_contact_forces_n = []
        self.episode_force_stats = ForceStatistics()
        self.protective_stopped = False
        self._setup_scene(options or {})
        self.read_forces()
        return self._observation(), {}

    def force_penalty_value(self, contacts: ContactAccounting) -> float:
        """F_p of this step on the whole-hand force (rewards.whole_hand_force_n), 0 in the no-F_p ablation."""
        w = self.config.reward
        force_n = rewards.whole_hand_force_n(contacts.mean_pad_force_n, len(self.world.robot.pad_names),
                                             contacts.mean_unsensed_force_n, contacts.mean_environment_force_n,
                                             w["unsensed_force_weight"], w["environment_force_weight"])
        penalty = rewards.excess_force_penalty(force_n, w["force_free_n"], w["force_weight_per_n"], w["force_limit_n"],
                                               w["force_over_limit_weight_per_n"], self.config.force_penalty)
        # Bounded per step (reward key force_penalty_max_per_step): a rigid-link impact reads 150-1300 N in a
        # substep, and an unbounded F_p of -60..-400 for that one step taught SAC to touch nothing at all
        # (runs/skills_v6: hand force 0.0 in every episode). Impacts are the protective stop's job; F_p shapes
        # sustained contact, where the cap (10 ~ 20 N whole-hand for grasp) is not reached by a gentle grip.
        cap = w.get("force_penalty_max_per_step")
        return max(penalty, -abs(float(cap))) if cap is not None else penalty

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        result = self.world.step(self.command(np.asarray(action, dtype=float)))
        contacts = result.contacts
        self.episode_force_stats.add(contacts)
        self.steps += 1
        self.read_forces()
        for normal_n, in_contact in zip(self.pad_normal_forces(), self.pads_in_contact(), strict=True):
            if in_contact:
                self.episode_contact_forces_n.append(normal_n)
        progress, achieved, failed = self._evaluate()
        # Protective stop (part of the environment, both variants): the robot holds; the episode ends failed.
        stopped = result.protective_stop
        self.protective_stopped = self.protective_stopped or stopped
        self.success_streak = self.success_streak + 1 if achieved and not stopped else 0
        success = self.success_streak >= int(self.config.extra.get("hold_steps", 1))
        failed = failed or stopped
        weights = self.config.reward
        reward = (rewards.time_penalty(weights["time_penalty"]) + progress
                  + self.force_penalty_value(contacts)
                  + rewards.success_bonus(success, weights["success"])
                  + rewards.failure_penalty(failed, weights["failure"])
                  + rewards.failure_penalty(stopped, weights["protective_stop"]))
        terminated = success or failed
        truncated = self.steps >= self.config.max_steps and not terminated
        info = {"is_success": success, "failed": failed, "contact_forces_n": list(self.pad_normal_forces()),
                "protective_stop": stopped,
                "hand_object_force_n": contacts.mean_hand_object_force_n,
                "pad_force_n": contacts.mean_pad_force_n, "unsensed_force_n": contacts.mean_unsensed_force_n,
                "environment_force_n": contacts.mean_environment_force_n,
                "max_hand_object_force_n": contacts.max_hand_object_force_n,
                "max_environment_force_n": contacts.max_environment_force_n}
        if stopped and self.world.protective_stop_event is not None:
            info["protective_stop_event"] = self.world.protective_stop_event.to_dict()
        return self._observation(), float(reward), terminated, truncated, info

    def _observation(self) -> np.ndarray:
        return np.concatenate([self.robot_observation(), self.force_observation(),
                               self._observe_task(), [self.steps / self.config.max_steps]]).astype(np.float32)

    def close(self) -> None:
        if self._owns_world:
            self.world.close()

    # ---- per skill -----------------------------------------------------------------------------
    def _setup_scene(self, options: dict) -> None:
        raise NotImplementedError

    def _observe_task(self) -> np.ndarray:
        raise NotImplementedError

    def _evaluate(self) -> tuple[float, bool, bool]:
        """(shaped progress reward terms, success condition met this step, unrecoverable failure)."""
        raise NotImplementedError
