"""Safety filter of the command path: per-step velocity bounds, contact-force stop, stale-command hold.

Pure functions on numpy arrays; sim_robot_node (and a hardware command relay) call them before a
command reaches the robot.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from vtdp_ros.graph.config import SafetyLimits


@dataclass(frozen=True)
class PadContact:
    """One pad's contact state: normal force (N) and its outward gel normal in the TCP frame."""

    name: str
    normal_force_n: float
    normal_in_tcp: np.ndarray


@dataclass
class FilteredCommand:
    """The command that may be executed, and why it differs from the request."""

    action: np.ndarray
    flags: list[str] = field(default_factory=list)


def twist_to_action(
    linear_mps: np.ndarray, angular_radps: np.ndarray, control_dt_s: float, tcp_offset_m: float
) -> np.ndarray:
    """TwistStamped in tool0 (velocity of tool0's origin) -> 6-D relative TCP-frame step.

    tool0 and TCP share orientation; the TCP sits ``tcp_offset_m`` along tool0 z, so its velocity
    is v + w x r.
    """
    offset = np.array([0.0, 0.0, tcp_offset_m])
    v_tcp = np.asarray(linear_mps, float) + np.cross(angular_radps, offset)
    return np.concatenate([v_tcp, np.asarray(angular_radps, float)]) * control_dt_s


def action_to_twist(action6: np.ndarray, control_dt_s: float, tcp_offset_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`twist_to_action`: (linear_mps, angular_radps) of tool0 in tool0."""
    action6 = np.asarray(action6, float)
    angular = action6[3:6] / control_dt_s
    v_tcp = action6[:3] / control_dt_s
    return v_tcp - np.cross(angular, [0.0, 0.0, tcp_offset_m]), angular


def pad_normal_in_tcp(tcp_quat_xyzw: np.ndarray, pad_quat_xyzw: np.ndarray) -> np.ndarray:
    """Outward gel normal (pad +z) expressed in the TCP frame."""
    r_tcp = Rotation.from_quat(tcp_quat_xyzw).as_matrix()
    r_pad = Rotation.from_quat(pad_quat_xyzw).as_matrix()
    return r_tcp.T @ r_pad[:, 2]


def filter_action(
    action7: np.ndarray,
    limits: SafetyLimits,
    control_dt_s: float,
    contacts: list[PadContact] | None = None,
) -> FilteredCommand:
    """Bound a 7-D relative TCP command {ax, ay, az, arx, ary, arz, ac} for one control step."""
    action = np.array(action7, dtype=float)
    if action.shape != (7,) or not np.isfinite(action).all():
        return FilteredCommand(np.zeros(7), ["invalid_command"])
    flags: list[str] = []
    for sl, speed, name in (
        (slice(0, 3), limits.max_linear_speed_m_s, "linear_speed"),
        (slice(3, 6), limits.max_angular_speed_rad_s, "angular_speed"),
    ):
        bound = speed * control_dt_s
        norm = float(np.linalg.norm(action[sl]))
        if norm > bound:
            action[sl] *= bound / norm
            flags.append(name)
    gripper_bound = limits.max_gripper_speed_m_s * control_dt_s
    if abs(action[6]) > gripper_bound:
        action[6] = np.sign(action[6]) * gripper_bound
        flags.append("gripper_speed")
    for pad in contacts or []:
        if pad.normal_force_n <= limits.max_pad_normal_force_n:
            continue
        normal = np.asarray(pad.normal_in_tcp, float)
        normal = normal / max(float(np.linalg.norm(normal)), 1e-12)
        into_contact = float(action[:3] @ normal)
        if into_contact > 0.0:
            action[:3] -= into_contact * normal
        if action[6] < 0.0:
            action[6] = 0.0  # no further closing
        flags.append(f"contact_limit_{pad.name}")
    return FilteredCommand(action, flags)


def bound_to_workspace(
    linear_mps: np.ndarray,
    angular_radps: np.ndarray,
    tcp_position_m: np.ndarray,
    tcp_quat_xyzw: np.ndarray,
    tcp_min_m: np.ndarray,
    tcp_max_m: np.ndarray,
    tcp_offset_m: float,
    horizon_s: float,
) -> tuple[np.ndarray, list[str]]:
    """Workspace bound of a tool0 twist: (linear_mps to execute, flags).

    The TCP velocity in base (v + w x r, rotated) is predicted ``horizon_s`` ahead; on an axis where that
    leaves the box moving outward, the base-frame component is removed (the angular part is kept; tool0's
    linear velocity compensates, so the TCP itself stops along that axis).
    """
    offset = np.array([0.0, 0.0, tcp_offset_m])
    angular = np.asarray(angular_radps, float)
    rotation = Rotation.from_quat(tcp_quat_xyzw).as_matrix()
    v_base = rotation @ (np.asarray(linear_mps, float) + np.cross(angular, offset))
    predicted = np.asarray(tcp_position_m, float) + v_base * horizon_s
    flags = []
    for axis, name in enumerate("xyz"):
        if (predicted[axis] < tcp_min_m[axis] and v_base[axis] < 0) or (
                predicted[axis] > tcp_max_m[axis] and v_base[axis] > 0):
            v_base[axis] = 0.0
            flags.append(f"workspace_{name}")
    if not flags:
        return np.asarray(linear_mps, float), flags
    return rotation.T @ v_base - np.cross(angular, offset), flags


def gripper_target_to_delta(target_width_m: float | None, current_target_m: float) -> float:
    """Relative width step toward an absolute width target (bounded later by :func:`filter_action`)."""
    if target_width_m is None or not np.isfinite(target_width_m):
        return 0.0
    return float(target_width_m - current_target_m)


class CommandWatchdog:
    """Real-time mode: a command older than ``stale_command_ms`` is replaced by a hold."""

    def __init__(self, stale_command_ms: float) -> None:
        self.stale_s = stale_command_ms / 1000.0
        self._last_t_s: float | None = None
        self._action6 = np.zeros(6)

    def feed(self, action6: np.ndarray, now_s: float) -> None:
        self._action6 = np.asarray(action6, float)
        self._last_t_s = now_s

    def current(self, now_s: float) -> tuple[np.ndarray, bool]:
        """(6-D step to execute, stale?) at ``now_s``; stale or absent commands hold (zeros)."""
        if self._last_t_s is None or now_s - self._last_t_s > self.stale_s:
            return np.zeros(6), self._last_t_s is not None
        return self._action6.copy(), False


class ProtectiveStopLatch:
    """The cell's protective stop in the command path: once the world reports one, it stays latched.

    The simulated world trips it itself (sim_bridge.contacts: environment force > 150 N or hand-object
    force > 40 N in a physics substep) and stops executing commands; the command path latches the event
    too, sends only holds while latched, and reports it (diagnostics, step flags) until the cell is reset,
    as a real UR5 needs an operator after a protective stop.
    """

    FLAG = "protective_stop"

    def __init__(self) -> None:
        self.event: dict | None = None

    @property
    def latched(self) -> bool:
        return self.event is not None

    def update(self, event: dict | None) -> bool:
        """Take the world's event (None: none); True exactly when this call latched a new stop."""
        if self.event is None and event is not None:
            self.event = dict(event)
            return True
        return False

    def hold_if_latched(self, linear_mps: np.ndarray, angular_radps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The twist to execute: zeros while latched."""
        if self.latched:
            return np.zeros(3), np.zeros(3)
        return np.asarray(linear_mps, float), np.asarray(angular_radps, float)

    def reset(self) -> None:
        self.event = None

    def diagnostic_status(self) -> tuple[str, str, str, dict]:
        """(name, level, message, values) for /diagnostics."""
        if self.event is None:
            return ("protective_stop", "ok", "not tripped", {})
        message = (f"PROTECTIVE STOP: {self.event.get('reason')} {self.event.get('force_n')} N > "
                   f"{self.event.get('limit_n')} N at {self.event.get('link')}; reset the cell")
        return ("protective_stop", "error", message, dict(self.event))
