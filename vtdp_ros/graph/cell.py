"""ROS-free core of the simulated cell nodes: commands through the safety filter into one SimWorld.

Lockstep mode: :meth:`SimCellCore.step_command` runs exactly one control step per command.
Real-time mode: commands feed a :class:`CommandWatchdog`; :meth:`SimCellCore.step_realtime` runs one
control step per control period with the newest command, or a hold when it is stale.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from vtdp_ros.graph.config import SafetyLimits
from vtdp_ros.graph.safety import (
    CommandWatchdog,
    PadContact,
    filter_action,
    gripper_target_to_delta,
    pad_normal_in_tcp,
    twist_to_action,
)

Mode = Literal["lockstep", "realtime"]


@dataclass
class StepReport:
    """What one control step executed."""

    sim_time_s: float
    requested: np.ndarray
    executed: np.ndarray
    flags: list[str] = field(default_factory=list)


@dataclass
class RobotState:
    """Robot state after a step, base frame, SI units."""

    sim_time_s: float
    joint_names: list[str]
    joint_positions_rad: np.ndarray
    joint_velocities_rad_s: np.ndarray
    tcp_position_m: np.ndarray
    tcp_quat_xyzw: np.ndarray
    force_tool0_n: np.ndarray
    torque_tool0_nm: np.ndarray
    gripper_width_m: float


class SimCellCore:
    """Owns the command path into a ``sim_bridge.world.SimWorld``."""

    def __init__(self, world, limits: SafetyLimits, mode: Mode) -> None:  # noqa: ANN001 - SimWorld
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode must be 'lockstep' or 'realtime', got {mode!r}")
        self.world = world
        self.limits = limits
        self.mode = mode
        self.control_dt_s = float(world.control_dt_s)
        self.tcp_offset_m = float(world.config.robot.gripper.tcp_offset_from_tool0_m)
        self.watchdog = CommandWatchdog(limits.stale_command_ms)
        self.gripper_target_m: float | None = None
        self._tactile_cache: tuple[float, list] | None = None
        self.steps = 0
        # one world, several callers (real-time: the camera renders in its own executor thread)
        self.lock = threading.RLock()

    # ---- commands ----------------------------------------------------------------------------
    def twist_to_action6(self, linear_mps: np.ndarray, angular_radps: np.ndarray) -> np.ndarray:
        return twist_to_action(linear_mps, angular_radps, self.control_dt_s, self.tcp_offset_m)

    def set_gripper_target(self, width_m: float) -> None:
        self.gripper_target_m = float(width_m)

    def feed_realtime(self, linear_mps: np.ndarray, angular_radps: np.ndarray, now_s: float) -> None:
        self.watchdog.feed(self.twist_to_action6(linear_mps, angular_radps), now_s)

    def step_command(
        self,
        linear_mps: np.ndarray,
        angular_radps: np.ndarray,
        on_substep: Callable[[float], None] | None = None,
    ) -> StepReport:
        """Lockstep: one control step for this command.

        With ``on_substep`` the step's physics runs one physics step at a time and the callback gets
        the sim time after each, so sensors can sample at their own rates inside a control step.
        """
        return self._step(self.twist_to_action6(linear_mps, angular_radps), [], on_substep)

    def step_realtime(self, now_s: float) -> StepReport:
        """Real-time: one control step with the newest command, or a hold if it is stale."""
        action6, stale = self.watchdog.current(now_s)
        return self._step(action6, ["stale_command_hold"] if stale else [])

    def _step(
        self, action6: np.ndarray, flags: list[str], on_substep: Callable[[float], None] | None = None
    ) -> StepReport:
        with self.lock:
            return self._step_locked(action6, flags, on_substep)

    def _step_locked(
        self, action6: np.ndarray, flags: list[str], on_substep: Callable[[float], None] | None
    ) -> StepReport:
        robot = self.world.robot
        ac = gripper_target_to_delta(self.gripper_target_m, robot.target_gripper_width_m())
        requested = np.concatenate([action6, [ac]])
        filtered = filter_action(requested, self.limits, self.control_dt_s, self.contacts())
        if on_substep is None:
            result = self.world.step(filtered.action)
        else:  # SimWorld.step split open: the same command, then its physics steps one by one
            result = robot.apply_action(filtered.action, self.control_dt_s)
            for _ in range(int(self.world.substeps)):
                self.world.step_physics(1)
                on_substep(float(self.world.sim_time_s))
        self.steps += 1
        flags = flags + filtered.flags + [f"clipped_{a}" for a in result.clipped_axes]
        return StepReport(float(self.world.sim_time_s), requested, np.asarray(result.executed_action), flags)

    # ---- sensors -------------------------------------------------------------------------------
    def tactile(self) -> list:
        """Tactile readings at the current sim time (read once per step, shared by all users)."""
        with self.lock:
            now = float(self.world.sim_time_s)
            if self._tactile_cache is None or self._tactile_cache[0] != now:
                self._tactile_cache = (now, self.world.read_tactile())
            return self._tactile_cache[1]

    def capture_camera(self):  # noqa: ANN201 - sim_bridge CameraFrame
        """One D415 frame of the current world state."""
        with self.lock:
            return self.world.capture_camera()

    def contacts(self) -> list[PadContact]:
        _, tcp_quat = self.world.robot.tcp_pose()
        return [
            PadContact(r.pad_name, float(r.normal_force_n), pad_normal_in_tcp(tcp_quat, r.pad_pose_base[1]))
            for r in self.tactile()
        ]

    def robot_state(self) -> RobotState:
        with self.lock:
            return self._robot_state_locked()

    def _robot_state_locked(self) -> RobotState:
        robot = self.world.robot
        position, quat = robot.tcp_pose()
        force, torque = robot.wrench_at_tool0()
        return RobotState(
            sim_time_s=float(self.world.sim_time_s),
            joint_names=list(robot.joint_names),
            joint_positions_rad=np.asarray(robot.joint_positions()),
            joint_velocities_rad_s=np.asarray(robot.joint_velocities()),
            tcp_position_m=np.asarray(position),
            tcp_quat_xyzw=np.asarray(quat),
            force_tool0_n=np.asarray(force),
            torque_tool0_nm=np.asarray(torque),
            gripper_width_m=float(robot.gripper_width_m()),
        )

    def reset(self, task: str | None, seed: int) -> None:
        with self.lock:
            self.world.reset(task=task or None, seed=int(seed))
        self.gripper_target_m = None
        self.watchdog = CommandWatchdog(self.limits.stale_command_ms)
        self._tactile_cache = None


class SensorSchedule:
    """Lockstep sensor cadence in sim time: due at most once per ``period_s``."""

    def __init__(self, rate_hz: float) -> None:
        self.period_s = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self.last_s: float | None = None

    def due(self, sim_time_s: float) -> bool:
        if self.last_s is not None and sim_time_s - self.last_s < self.period_s - 1e-9:
            return False
        self.last_s = sim_time_s
        return True

    def reset(self) -> None:
        self.last_s = None
