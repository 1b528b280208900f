"""numpy <-> JointState, PoseStamped, WrenchStamped, TwistStamped."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from sensor_msgs.msg import JointState

from msgs_py.errors import MessageFormatError
from msgs_py.stamps import make_header, time_to_ns


def _vec3(values: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float).reshape(-1)
    if array.shape != (3,):
        raise ValueError(f"{name} must have 3 elements, got {array.shape}")
    return array


def _finite(values: np.ndarray, field: str) -> np.ndarray:
    if not np.isfinite(values).all():
        raise MessageFormatError(field, f"non-finite values {values.tolist()}")
    return values


@dataclass(frozen=True)
class JointStateData:
    """Joint names with positions (rad or m), velocities and efforts (empty when absent)."""

    stamp_ns: int
    names: list[str]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def joint_state_to_msg(
    names: Sequence[str],
    position: Sequence[float] | np.ndarray,
    velocity: Sequence[float] | np.ndarray | None = None,
    effort: Sequence[float] | np.ndarray | None = None,
    stamp_ns: int = 0,
    frame_id: str = "",
) -> JointState:
    """JointState; velocity and effort are optional (empty arrays)."""
    msg = JointState()
    msg.header = make_header(frame_id, stamp_ns)
    msg.name = list(names)
    msg.position = np.asarray(position, dtype=float).tolist()
    msg.velocity = [] if velocity is None else np.asarray(velocity, dtype=float).tolist()
    msg.effort = [] if effort is None else np.asarray(effort, dtype=float).tolist()
    if len(msg.position) != len(msg.name):
        raise ValueError(f"{len(msg.name)} names but {len(msg.position)} positions")
    return msg


def msg_to_joint_state(msg: JointState, expected_names: Sequence[str] | None = None) -> JointStateData:
    """Arrays from JointState; with ``expected_names`` they come back in that order."""
    names = list(msg.name)
    n = len(names)
    arrays = {}
    for field in ("position", "velocity", "effort"):
        values = np.asarray(getattr(msg, field), dtype=float)
        if values.size not in (0, n):
            raise MessageFormatError(field, f"{values.size} values for {n} names")
        if field == "position" and values.size != n:
            raise MessageFormatError("position", f"{values.size} values for {n} names")
        arrays[field] = _finite(values, field)
    if len(set(names)) != n:
        raise MessageFormatError("name", f"duplicate joint names {names}")
    if expected_names is not None:
        missing = [name for name in expected_names if name not in names]
        if missing:
            raise MessageFormatError("name", f"missing joints {missing}")
        order = [names.index(name) for name in expected_names]
        names = list(expected_names)
        arrays = {k: (v[order] if v.size else v) for k, v in arrays.items()}
    return JointStateData(time_to_ns(msg.header.stamp), names, arrays["position"], arrays["velocity"], arrays["effort"])


def pose_to_msg(
    position_m: Sequence[float] | np.ndarray,
    quat_xyzw: Sequence[float] | np.ndarray,
    frame_id: str,
    stamp_ns: int = 0,
) -> PoseStamped:
    """PoseStamped from a position (m) and a unit quaternion (x, y, z, w)."""
    p = _vec3(position_m, "position_m")
    q = np.asarray(quat_xyzw, dtype=float).reshape(-1)
    if q.shape != (4,):
        raise ValueError(f"quat_xyzw must have 4 elements, got {q.shape}")
    msg = PoseStamped()
    msg.header = make_header(frame_id, stamp_ns)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in p)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in q)
    return msg


def msg_to_pose(msg: PoseStamped) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), quat_xyzw (4,)); the quaternion must be finite and of unit norm (+-1e-3)."""
    p, o = msg.pose.position, msg.pose.orientation
    position = _finite(np.array([p.x, p.y, p.z]), "pose.position")
    quat = _finite(np.array([o.x, o.y, o.z, o.w]), "pose.orientation")
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > 1e-3:
        raise MessageFormatError("pose.orientation", f"quaternion norm {norm:.4f} is not 1")
    return position, quat / norm


def wrench_to_msg(
    force_n: Sequence[float] | np.ndarray,
    torque_nm: Sequence[float] | np.ndarray,
    frame_id: str,
    stamp_ns: int = 0,
) -> WrenchStamped:
    """WrenchStamped from force (N) and torque (N m)."""
    f, t = _vec3(force_n, "force_n"), _vec3(torque_nm, "torque_nm")
    msg = WrenchStamped()
    msg.header = make_header(frame_id, stamp_ns)
    msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = (float(v) for v in f)
    msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = (float(v) for v in t)
    return msg


def msg_to_wrench(msg: WrenchStamped) -> tuple[np.ndarray, np.ndarray]:
    """(force_n (3,), torque_nm (3,))."""
    f, t = msg.wrench.force, msg.wrench.torque
    return (
        _finite(np.array([f.x, f.y, f.z]), "wrench.force"),
        _finite(np.array([t.x, t.y, t.z]), "wrench.torque"),
    )


def contact_to_wrench_msg(
    normal_force_n: float,
    shear_force_n: Sequence[float] | np.ndarray,
    torque_nm: float,
    frame_id: str,
    stamp_ns: int = 0,
) -> WrenchStamped:
    """GelSight contact force in the pad frame: normal = z, shear = (x, y), torque.z about the normal."""
    shear = np.asarray(shear_force_n, dtype=float).reshape(-1)
    if shear.shape != (2,):
        raise ValueError(f"shear_force_n must have 2 elements, got {shear.shape}")
    return wrench_to_msg([shear[0], shear[1], normal_force_n], [0.0, 0.0, torque_nm], frame_id, stamp_ns)


def wrench_msg_to_contact(msg: WrenchStamped) -> tuple[float, np.ndarray, float]:
    """(normal_force_n, shear_force_n (2,), torque_nm) from a pad-frame contact wrench."""
    force, torque = msg_to_wrench(msg)
    return float(force[2]), force[:2].copy(), float(torque[2])


def twist_to_msg(
    linear_mps: Sequence[float] | np.ndarray,
    angular_radps: Sequence[float] | np.ndarray,
    frame_id: str,
    stamp_ns: int = 0,
) -> TwistStamped:
    """TwistStamped from linear (m/s) and angular (rad/s) velocity."""
    lin, ang = _vec3(linear_mps, "linear_mps"), _vec3(angular_radps, "angular_radps")
    msg = TwistStamped()
    msg.header = make_header(frame_id, stamp_ns)
    msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = (float(v) for v in lin)
    msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z = (float(v) for v in ang)
    return msg


def msg_to_twist(msg: TwistStamped) -> tuple[np.ndarray, np.ndarray]:
    """(linear_mps (3,), angular_radps (3,))."""
    lin, ang = msg.twist.linear, msg.twist.angular
    return (
        _finite(np.array([lin.x, lin.y, lin.z]), "twist.linear"),
        _finite(np.array([ang.x, ang.y, ang.z]), "twist.angular"),
    )
