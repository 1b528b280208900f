"""Scripted, privileged solvers of the skill environments: test oracles, not skills.

They read the simulator's ground truth (block pose, handle pose, true size) that no deployed skill has,
and act through the env's own action space, so every per-step bound, the compliant gripper, the contact
accounting and the protective stop apply exactly as they do to the SAC policy. They exist to show that
each env is solvable under its contact rules (tests/skills/test_oracles.py); they are never presented
as a trained skill.
"""

from __future__ import annotations

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from sim_bridge.tasks.reference import (
    GENTLE_GRIP_SAFETY,
    OPEN_WIDTH_M,
    PB_GRIP_EXTRA_N,
    down_pose,
    grip_force_n,
    object_grasp_z_m,
    squeeze_width_m,
)
from sim_bridge.transforms import invert, wrap_symmetric


def _pose_action(env, target: np.ndarray, width_m: float, speed: float = 1.0) -> np.ndarray:
    """Env action ([-1, 1] on the env's axes) servoing the commanded TCP towards ``target`` (4x4, base)."""
    robot = env.world.robot
    delta = invert(robot.target_tcp_matrix()) @ target
    full = np.zeros(7)
    full[:3] = delta[:3, 3]
    full[3:6] = Rotation.from_matrix(delta[:3, :3]).as_rotvec()
    full[6] = width_m - robot.target_gripper_width_m()
    bounds = np.array([env.action_scale[i] for i in range(len(env.axis_index))])
    action = full[env.axis_index] / bounds
    translation = [i for i, a in enumerate(env.config.action_axes) if a in ("ax", "ay", "az")]
    norm = float(np.max(np.abs(action[translation]))) if translation else 0.0
    if norm > speed:
        action[translation] *= speed / norm
    return np.clip(action, -1.0, 1.0)


def _rise_first(here: np.ndarray, above: np.ndarray) -> np.ndarray:
    """The pose to servo to on the way to ``above``: straight up first while low and off to the side, so the
    fingers never sweep the object."""
    if here[2] < above[2, 3] - 0.01 and np.linalg.norm(here[:2] - above[:2, 3]) > 0.02:
        target = above.copy()
        target[:2, 3] = here[:2]
        return target
    return above


def _unslowed(env, speed: float) -> float:
    """``speed`` (a fraction of the full per-step bound) as an action under the env's proximity speed scaling
    (skill keys slow_zone_m / slow_translation_scale): the same mm per step, at most the slowed bound."""
    extra = env.config.extra
    slow = float(extra.get("slow_translation_scale", 1.0)) if extra.get("slow_zone_m") else 1.0
    return min(1.0, speed / slow)


class GraspOracle:
    """Rise above the block, descend open, squeeze gently through the compliant drive, lift."""

    def __init__(self, env, grip_safety: float = 4.0, approach_m: float = 0.05) -> None:
        self.env = env
        self.grip_safety = grip_safety   # x the per-finger force that just holds the block (privileged mass)
        self.approach_m = approach_m
        self.phase = "above"
        self.wait = 0

    def reset(self) -> None:
        self.phase = "above"
        self.wait = 0

    def hold_force_n(self) -> float:
        """grip_safety x the per-finger force that just holds the block (its true mass and friction)."""
        world = self.env.world
        mass_kg, friction = p.getDynamicsInfo(self.env.block.body_id, -1, physicsClientId=world.client)[:2]
        weight_n = mass_kg * world.config.sensors.world.gravity_m_s2
        pad_friction = world.config.sensors.gelsight_mini.friction
        return float(np.clip(self.grip_safety * weight_n / (2 * friction * pad_friction), 3.0, 12.0))

    def act(self) -> np.ndarray:
        env = self.env
        robot = env.world.robot
        block = env.block.pose(env.world)
        position = block[:3, 3]
        size_m = env.block.size_m
        yaw = wrap_symmetric(np.arctan2(block[1, 0], block[0, 0]), np.pi / 2)
        grasp_z = object_grasp_z_m(position, size_m[2])
        here = robot.tcp_matrix()[:3, 3]
        if self.phase == "above":
            target = down_pose(np.array([position[0], position[1], grasp_z + self.approach_m]), yaw)
            # Rise first when low and off to the side, so the fingers never sweep the block.
            if here[2] < grasp_z + self.approach_m - 0.01 and np.linalg.norm(here[:2] - position[:2]) > 0.02:
                target = down_pose(np.array([here[0], here[1], grasp_z + self.approach_m]), yaw)
            if np.linalg.norm(here - target[:3, 3]) < 0.004:
                self.phase = "descend"
            return _pose_action(env, target, OPEN_WIDTH_M)
        if self.phase == "descend":
            target = down_pose(np.array([position[0], position[1], grasp_z]), yaw)
            if np.linalg.norm(here - target[:3, 3]) < 0.003:
                self.phase = "squeeze"
            return _pose_action(env, target, OPEN_WIDTH_M, speed=0.5)
        hold = robot.target_tcp_matrix()
        if self.phase == "squeeze":
            force_n = self.hold_force_n()
            width_m = squeeze_width_m(float(size_m[1]), env.world, force_n)
            if abs(robot.target_gripper_width_m() - width_m) < 1e-4:
                self.wait += 1
                if self.wait >= 4 and env.grasped():
                    self.phase = "lift"
            return _pose_action(env, hold, width_m)
        width_m = robot.target_gripper_width_m()
        lift = hold.copy()
        lift[2, 3] = object_grasp_z_m(env.block_start, size_m[2]) + env.goal["target_lift_m"] + 0.015
        return _pose_action(env, lift, width_m, speed=0.5)


def run_episode(env, oracle, seed: int) -> dict:
    """One oracle episode; the info of its last step plus the episode length."""
    env.reset(seed=seed)
    oracle.reset()
    info: dict = {}
    steps = 0
    while steps < env.config.max_steps:
        _, _, terminated, truncated, info = env.step(oracle.act())
        steps += 1
        if terminated or truncated:
            break
    return {**info, "steps": steps}


class HorizontalPullOracle:
    """Above the handle's stem, descend slowly, pinch it with the pads, pull out along the drawer's axis,
    slower as the pinch creeps along the stem (a rigid finger on the cap spikes past the crush limit)."""

    # The pads pinch the middle of the 60 mm stem (CP.yaml): 19 mm of clearance between the rigid fingers
    # (22 mm along the stem) and the panel, and the cap. On the former 36 mm stem it was 7 mm, and a cloned
    # policy 4-7 mm off put a finger into the carcass (runs/skills_v9, v11). Measured on the 60 mm stem: 4 of 4
    # seeds at every pinch inset in -15 .. +15 mm, 0 stops. The longer stem also leaves room for 12 mm of creep
    # before a re-pinch, so the pull runs faster: 99-135 steps (6 seeds) against 117-165 at 6 mm / (0.05, 0.14).
    stem_inset_m = 0.0
    regrasp_slip_m = 0.012
    pull_speed = (0.1, 0.3)   # fraction of the per-step bound: at regrasp slip, at no slip

    def __init__(self, env, grip_force_n: float = 8.0, approach_m: float = 0.06) -> None:
        self.env = env
        self.grip_force_n = grip_force_n
        self.approach_m = approach_m
        self.reset()

    def reset(self) -> None:
        self.phase = "above"
        self.wait = 0
        self.grasp_in_handle: np.ndarray | None = None

    def _grasp_pose(self) -> np.ndarray:
        env = self.env
        handle = env.cabinet.handle_pose(env.world)
        base = env.cabinet.base_pose(env.world)
        yaw = float(np.arctan2(base[1, 0], base[0, 0]))
        grasp = handle.copy()
        grasp[:3, 3] = handle[:3, 3] + handle[:3, 0] * self.stem_inset_m
        grasp[:3, :3] = down_pose(np.zeros(3), yaw)[:3, :3]
        return grasp

    def act(self) -> np.ndarray:
        env = self.env
        robot = env.world.robot
        here = robot.tcp_matrix()[:3, 3]
        stem_width_m = env.cabinet.spec.handle_size_m[1]
        if self.phase in ("above", "descend"):
            grasp = self._grasp_pose()
            above = grasp.copy()
            above[2, 3] += self.approach_m
            if self.phase == "above":
                target = _rise_first(here, above)
                if np.linalg.norm(here - above[:3, 3]) < 0.004:
                    self.phase = "descend"
                return _pose_action(env, target, OPEN_WIDTH_M)
            if np.linalg.norm(here - grasp[:3, 3]) < 0.0015:
                self.phase = "squeeze"
            return _pose_action(env, grasp, OPEN_WIDTH_M, speed=_unslowed(env, 0.3))
        handle = env.cabinet.handle_pose(env.world)
        if self.phase == "squeeze":
            width_m = squeeze_width_m(stem_width_m, env.world, self.grip_force_n)
            if abs(robot.target_gripper_width_m() - width_m) < 1e-4:
                self.wait += 1
                if self.wait >= 4:
                    self.phase = "pull"
                    self.grasp_in_handle = invert(handle) @ robot.tcp_matrix()
            return _pose_action(env, robot.target_tcp_matrix(), width_m)
        slip_m = self.grasp_in_handle[0, 3] - (invert(handle) @ robot.tcp_matrix())[0, 3]
        if slip_m > self.regrasp_slip_m:   # open a little, re-pinch where the pads are now
            self.phase, self.wait = "descend", 0
            return _pose_action(env, robot.target_tcp_matrix(), 0.032)
        fraction = float(np.clip(slip_m / self.regrasp_slip_m, 0.0, 1.0))
        speed = self.pull_speed[1] + fraction * (self.pull_speed[0] - self.pull_speed[1])
        speed = _unslowed(env, speed)
        ahead = np.eye(4)
        ahead[0, 3] = -0.02   # the handle frame's -x is the drawer's way out
        return _pose_action(env, handle @ self.grasp_in_handle @ ahead, robot.target_gripper_width_m(), speed)


# ---- Skills v2 item 6: coverage (object families, both rotation signs, a cup with a ball, the lid arc) ----
def _family(env) -> str:
    """The env's object family this episode ("block" for an env without family keys)."""
    weights = env.family_weights() if hasattr(env, "family_weights") else None
    return env.object_family if weights is not None else "block"


class FamilyGraspOracle:
    """Grasp on every object family. Blocks: exactly GraspOracle (delegated). Knob, drawer handle, cup: rise
    above the pinch point, descend open, squeeze the pads to a gentle force through the compliant drive;
    then the cup is lifted with its ball, a knob or handle is only held still (their success is the pinch)."""

    def __init__(self, env, approach_m: float = 0.06, fixed_grip_n: float = 6.0, cup_grip_max_n: float = 12.0) -> None:
        self.env = env
        self.approach_m = approach_m
        self.fixed_grip_n = fixed_grip_n      # per finger on a knob / stem: nothing to carry, only to hold
        self.cup_grip_max_n = cup_grip_max_n  # per finger: two pads stay well below the 40 N crush limit
        self.block_oracle = GraspOracle(env)
        self.reset()

    def reset(self) -> None:
        self.block_oracle.reset()
        self.phase = "above"
        self.wait = 0
        self._width_m: float | None = None

    def _grasp(self) -> tuple[np.ndarray, float]:
        """(TCP grasp pose, commanded squeeze width) of this episode's object (privileged ground truth)."""
        from sim_bridge.skill_envs import families

        env = self.env
        world = env.world
        target = env.block
        yaw = families.grasp_yaw_rad(target, world)
        if isinstance(target, families.HandleTarget):
            grasp = target.pose(world) @ _offset(np.array([HorizontalPullOracle.stem_inset_m, 0.0, 0.0]))
            grasp[:3, :3] = down_pose(np.zeros(3), yaw)[:3, :3]
            return grasp, squeeze_width_m(target.size_m[1], world, self.fixed_grip_n)
        if isinstance(target, families.KnobTarget):
            grasp = down_pose(target.position(world) + np.array([0.0, 0.0, 0.004]), yaw)
            return grasp, squeeze_width_m(target.size_m[1], world, self.fixed_grip_n)
        bottom = target.cup.position(world)
        grasp = down_pose(bottom + np.array([0.0, 0.0, target.grasp_height_m()]), yaw)
        if self._width_m is None:
            ball_kg = p.getDynamicsInfo(target.cup.ball_id, -1, physicsClientId=world.client)[0]
            force_n = min(grip_force_n(world, target.body_id, ball_kg, GENTLE_GRIP_SAFETY) + PB_GRIP_EXTRA_N,
                          self.cup_grip_max_n)
            self._width_m = squeeze_width_m(target.size_m[1], world, force_n)
        return grasp, self._width_m

    def act(self) -> np.ndarray:
        env = self.env
        family = _family(env)
        if family == "block":
            return self.block_oracle.act()
        robot = env.world.robot
        here = robot.tcp_matrix()[:3, 3]
        if self.phase in ("above", "descend"):
            if self.phase == "above":
                # seen from above; the descent goes to this pose (a cup nudged by a finger must not be chased)
                self._grasp_pose, _ = self._grasp()
            grasp = self._grasp_pose
            if self.phase == "above":
                above = grasp.copy()
                above[2, 3] += self.approach_m
                target = _rise_first(here, above)
                if np.linalg.norm(here - above[:3, 3]) < 0.004:
                    self.phase = "descend"
                return _pose_action(env, target, OPEN_WIDTH_M)
            if np.linalg.norm(here - grasp[:3, 3]) < 0.002:
                self.phase = "squeeze"
            return _pose_action(env, grasp, OPEN_WIDTH_M, speed=0.3)
        # Squeeze and hold at the grasp pose itself: the commanded pose runs a little ahead of the measured
        # one on the descent, and holding that would press the pads along the fixed knob / stem.
        hold = self._grasp_pose
        if self.phase == "squeeze":
            _, width_m = self._grasp()
            if abs(robot.target_gripper_width_m() - width_m) < 1e-4:
                self.wait += 1
                if self.wait >= 4 and env.grasped():
                    self.phase = "lift" if family == "cup" else "hold"
            return _pose_action(env, hold, width_m)
        width_m = robot.target_gripper_width_m()
        if self.phase == "hold":
            return _pose_action(env, hold, width_m)
        lift = hold.copy()
        lift[2, 3] = self._grasp_pose[2, 3] + env.goal["target_lift_m"] + 0.015
        return _pose_action(env, lift, width_m, speed=0.5)


def _offset(offset_m: np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, 3] = offset_m
    return transform


class RotateOracle:
    """Turn the gripper about the env's rotation axis (tool x or y) until the held object (block or cup) is at the
    goal angle.

    Servoes on the object's own angle (privileged), so a lag of the object in the pinch is made up; at most
    ``speed`` x the per-step rotation bound, proportional over the last ``slow_rad``. The grip is held, except
    for a cup pinched with less than ``cup_min_pad_n`` per pad where ``randomization.cup_grip_n`` draws such
    starts: then the oracle first closes by ``tighten_step_m`` per step without turning, up to that mean force
    or a squeeze of ``cup_max_squeeze_m`` (a pad that lost the cup must not close the hand to zero width)."""

    def __init__(self, env, speed: float = 1.0, slow_rad: float = 0.25, cup_min_pad_n: float = 5.0,
                 tighten_step_m: float = 0.002, cup_max_squeeze_m: float = 0.03, cup_pour_pad_n: float = 6.0,
                 pour_n_per_rad_lag: float = 40.0) -> None:
        self.env = env
        self.speed = speed
        self.slow_rad = slow_rad
        self.cup_min_pad_n = cup_min_pad_n
        self.tighten_step_m = tighten_step_m
        self.cup_max_squeeze_m = cup_max_squeeze_m   # 30 mm: ~9 N per finger through the compliant drive
        self.cup_pour_pad_n = cup_pour_pad_n   # force-target gripper mode: the grip asked for a cup
        self.pour_n_per_rad_lag = pour_n_per_rad_lag

    def reset(self) -> None:
        pass

    def act(self) -> np.ndarray:
        env = self.env
        action = np.zeros(len(env.axis_index))
        axes = env.config.action_axes
        squeeze_m = env.block.size_m[1] - env.world.robot.target_gripper_width_m()
        # only where the set-up draws light cup grips: the committed recipe's demos stay as they were
        light_grips = "cup_grip_n" in env.config.randomization
        if env.gripper_force_target_range_n() is not None and "ac" in axes:
            # force-target gripper: a cup is held at the pour grip throughout (the grip re-tightens as the cup
            # tips), any other object at the range's floor (no squeeze added)
            target_n = 0.0
            lag_rad = 0.0
            if _family(env) == "cup":
                # slip-reactive: a cup that lags the turn is gripped harder, and the turn waits meanwhile
                lag_rad = abs(env.gripper_angle_rad() - env.object_angle_rad())
                target_n = self.cup_pour_pad_n + self.pour_n_per_rad_lag * max(0.0, lag_rad - 0.03)
            action[axes.index("ac")] = env.gripper_action_for_force(target_n)
            if (_family(env) == "cup" and squeeze_m < self.cup_max_squeeze_m
                    and (float(np.mean(env.pad_normal_forces())) < self.cup_min_pad_n or lag_rad > 0.12)):
                return np.clip(action, -1.0, 1.0)   # tighten first, without turning
            light_grips = False
        light_pinch = (float(np.mean(env.pad_normal_forces())) < self.cup_min_pad_n
                       and squeeze_m < self.cup_max_squeeze_m)
        if light_grips and _family(env) == "cup" and "ac" in axes and light_pinch:
            action[axes.index("ac")] = -self.tighten_step_m / env.action_scale[axes.index("ac")]
            return np.clip(action, -1.0, 1.0)
        error_rad = env.goal["angle_rad"] - env.object_angle_rad()
        fraction = float(np.clip(error_rad / self.slow_rad, -1.0, 1.0))
        speed = self.speed
        if _family(env) == "cup" and "solver_cup_turn_speed" in env.config.extra:
            # opt-in skill key: a cup turned at the full 0.05 rad/step lags the grip by 0.3-0.5 rad at 0.9 rad (the
            # cup and its ball lag the pinch; 6 of 12 pours to -1.8 rad); at 0.4 of it the lag stays below 0.03
            # and 9 of 12 pour (RotateEnv, committed set-up, seeds 3,000,000+)
            speed = float(env.config.extra["solver_cup_turn_speed"])
        action[axes.index(env.rotation_axis_name)] = speed * fraction
        return np.clip(action, -1.0, 1.0)


class MoveOracle:
    """Carry the held object (block, or a cup with its ball) in a straight line to the goal position.

    The TCP servoes by the object's remaining offset (privileged object position), at ``speed`` x the
    per-step bound (``cup_speed`` with a cup: a gentler start and stop keeps the ball in). The set-up grip
    of a heavy block can be too weak to carry it: once the object has slid ``slip_m`` in the pinch, the
    oracle squeezes 1 mm tighter per step (up to ``max_pad_n`` per pad) and halves its speed."""

    def __init__(self, env, speed: float = 0.5, cup_speed: float = 0.5, slip_m: float = 0.003,
                 max_pad_n: float = 9.0) -> None:
        self.env = env
        self.speed = speed
        self.cup_speed = cup_speed
        self.slip_m = slip_m
        self.max_pad_n = max_pad_n
        self.reset()

    def reset(self) -> None:
        self.offset0: np.ndarray | None = None

    def act(self) -> np.ndarray:
        env = self.env
        robot = env.world.robot
        offset = env.block.position(env.world) - robot.tcp_matrix()[:3, 3]
        if self.offset0 is None:
            self.offset0 = offset
        target = robot.target_tcp_matrix().copy()
        target[:3, 3] += env.goal["target_position_m"] - env.block.position(env.world)
        speed = self.cup_speed if _family(env) == "cup" else self.speed
        width_m = robot.target_gripper_width_m()
        if float(np.linalg.norm(offset - self.offset0)) > self.slip_m:
            speed *= 0.5
            if max(env.pad_normal_forces()) < self.max_pad_n:
                width_m -= 0.001
        return _pose_action(env, target, width_m, speed=speed)


class LidOpenOracle:
    """Follow the knob's arc about the hinge (as the OP reference): the commanded grip pose is the start grip
    turned about the hinge axis by a commanded angle that advances 0.02 rad/step (0.01 past 0.8 rad, where
    the wrist turns past ~45 deg); it stops advancing once the lid itself is within ``lead_rad`` of the goal
    (the compliant pinch lets the lid lag the command a little), then holds."""

    def __init__(self, env, lead_rad: float = 0.03) -> None:
        self.env = env
        self.lead_rad = lead_rad
        self.reset()

    def reset(self) -> None:
        self.grip_in_hinge: np.ndarray | None = None
        self.angle_rad = 0.0

    def act(self) -> np.ndarray:
        env = self.env
        robot = env.world.robot
        if self.grip_in_hinge is None:   # the grip in the lid's frame, wherever the lid starts
            self.angle_rad = env.lid_angle_rad()
            opened = np.eye(4)
            opened[:3, :3] = Rotation.from_rotvec(env.hinge_axis_local * self.angle_rad).as_matrix()
            self.grip_in_hinge = invert(env.hinge_start @ opened) @ robot.target_tcp_matrix()
        if env.lid_angle_rad() < env.goal["lid_angle_rad"] - self.lead_rad:
            self.angle_rad += 0.02 if self.angle_rad < 0.8 else 0.01
        rotation = np.eye(4)
        rotation[:3, :3] = Rotation.from_rotvec(env.hinge_axis_local * self.angle_rad).as_matrix()
        target = env.hinge_start @ rotation @ self.grip_in_hinge
        return _pose_action(env, target, robot.target_gripper_width_m())


ORACLES = {"grasp": FamilyGraspOracle, "horizontal_pull": HorizontalPullOracle, "rotate": RotateOracle,
           "move": MoveOracle, "open_lid": LidOpenOracle}


def solver_figures(env, episodes: int, seed: int = 0) -> dict:
    """The registered solver of ``env``'s skill over seeds seed .. seed+episodes-1: success (pooled and per
    object family), protective stops, the largest whole-hand force of any substep, episode lengths."""
    oracle = ORACLES[env.skill_name](env)
    by_family: dict[str, list[bool]] = {}
    stops, max_hand_n, steps = 0, 0.0, []
    for episode in range(episodes):
        result = run_episode(env, oracle, seed + episode)
        by_family.setdefault(env.object_family, []).append(bool(result["is_success"]))
        stops += int(env.protective_stopped)
        max_hand_n = max(max_hand_n, env.episode_force_stats.max_hand_force_n)
        steps.append(result["steps"])
    pooled = [s for v in by_family.values() for s in v]
    return {"skill": env.skill_name, "episodes": episodes, "success_rate": round(float(np.mean(pooled)), 4),
            "success_by_family": {f: f"{sum(v)}/{len(v)}" for f, v in sorted(by_family.items())},
            "protective_stops": stops, "max_hand_force_n": round(max_hand_n, 2),
            "steps_min_max": [int(min(steps)), int(max(steps))]}
