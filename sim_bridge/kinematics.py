"""UR5 kinematics from the DH table: forward kinematics, geometric Jacobian, damped-least-squares IK.

Frames: `base` is the DH base frame (the simulation's world frame); the flange is `tool0`; the TCP is
tool0 translated along its z axis by the gripper's TCP offset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DHParameters:
    d_m: np.ndarray
    a_m: np.ndarray
    alpha_rad: np.ndarray

    @classmethod
    def from_lists(cls, d: list[float], a: list[float], alpha: list[float]) -> DHParameters:
        return cls(np.asarray(d, float), np.asarray(a, float), np.asarray(alpha, float))


def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Standard DH link transform Rz(theta) Tz(d) Tx(a) Rx(alpha)."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def forward_kinematics_chain(q: np.ndarray, dh: DHParameters) -> list[np.ndarray]:
    """Transforms base->frame_i for i = 0..6 (frame 0 is the base, frame 6 the flange tool0)."""
    frames = [np.eye(4)]
    transform = np.eye(4)
    for i in range(6):
        transform = transform @ dh_transform(q[i], dh.d_m[i], dh.a_m[i], dh.alpha_rad[i])
        frames.append(transform)
    return frames


def forward_kinematics(q: np.ndarray, dh: DHParameters, tool_offset: np.ndarray | None = None) -> np.ndarray:
    """4x4 pose of tool0 (or of tool0 @ tool_offset) in the base frame."""
    flange = forward_kinematics_chain(np.asarray(q, float), dh)[-1]
    return flange if tool_offset is None else flange @ tool_offset


def geometric_jacobian(q: np.ndarray, dh: DHParameters, tool_offset: np.ndarray | None = None) -> np.ndarray:
    """6x6 Jacobian [v; w] of the tool point in the base frame."""
    frames = forward_kinematics_chain(np.asarray(q, float), dh)
    end = frames[-1] if tool_offset is None else frames[-1] @ tool_offset
    p_end = end[:3, 3]
    jac = np.zeros((6, 6))
    for i in range(6):
        z = frames[i][:3, 2]
        p = frames[i][:3, 3]
        jac[:3, i] = np.cross(z, p_end - p)
        jac[3:, i] = z
    return jac


def rotation_error(r_target: np.ndarray, r_current: np.ndarray) -> np.ndarray:
    """Axis-angle vector (base frame) rotating r_current onto r_target."""
    r_err = r_target @ r_current.T
    cos_angle = np.clip((np.trace(r_err) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos_angle)
    axis_raw = np.array([r_err[2, 1] - r_err[1, 2], r_err[0, 2] - r_err[2, 0], r_err[1, 0] - r_err[0, 1]])
    if angle < 1e-9:
        return 0.5 * axis_raw
    if np.pi - angle < 1e-6:
        # Near pi the antisymmetric part vanishes; recover the axis from the symmetric part.
        w, v = np.linalg.eigh(r_err)
        axis = v[:, np.argmax(w)]
        return axis * angle
    return axis_raw / (2.0 * np.sin(angle)) * angle


def solve_ik(
    target: np.ndarray,
    q_seed: np.ndarray,
    dh: DHParameters,
    tool_offset: np.ndarray | None = None,
    iterations: int = 50,
    damping: float = 0.01,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    tolerance_m: float = 1e-4,
) -> tuple[np.ndarray, float]:
    """Damped least squares from q_seed toward the 4x4 target. Returns (q, position_error_m)."""
    q = np.asarray(q_seed, float).copy()
    position_error = np.inf
    for _ in range(iterations):
        current = forward_kinematics(q, dh, tool_offset)
        error = np.concatenate([target[:3, 3] - current[:3, 3], rotation_error(target[:3, :3], current[:3, :3])])
        position_error = float(np.linalg.norm(error[:3]))
        if position_error < tolerance_m and np.linalg.norm(error[3:]) < 1e-3:
            break
        jac = geometric_jacobian(q, dh, tool_offset)
        jjt = jac @ jac.T + (damping**2) * np.eye(6)
        q = q + jac.T @ np.linalg.solve(jjt, error)
        if lower is not None and upper is not None:
            q = np.clip(q, lower, upper)
    current = forward_kinematics(q, dh, tool_offset)
    position_error = float(np.linalg.norm(target[:3, 3] - current[:3, 3]))
    return q, position_error


def translation_matrix(offset: np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, 3] = offset
    return transform
