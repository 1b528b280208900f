"""Small rigid-transform helpers (quaternions are x, y, z, w as in PyBullet and ROS)."""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation


def pose_to_matrix(position: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, :3] = Rotation.from_quat(quat_xyzw).as_matrix()
    transform[:3, 3] = position
    return transform


def matrix_to_pose(transform: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return transform[:3, 3].copy(), Rotation.from_matrix(transform[:3, :3]).as_quat()


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(rotvec).as_matrix()


def matrix_to_rpy(rotation: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z) of a rotation matrix."""
    with warnings.catch_warnings():
        # At pitch = +-90 deg scipy warns about gimbal lock; any valid decomposition is fine for URDF.
        warnings.simplefilter("ignore", UserWarning)
        return Rotation.from_matrix(rotation).as_euler("xyz")


def quat_to_matrix(quat_xyzw: np.ndarray) -> np.ndarray:
    return Rotation.from_quat(quat_xyzw).as_matrix()


def transform_points(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ transform[:3, :3].T + transform[:3, 3]


def invert(transform: np.ndarray) -> np.ndarray:
    inverse = np.eye(4)
    inverse[:3, :3] = transform[:3, :3].T
    inverse[:3, 3] = -transform[:3, :3].T @ transform[:3, 3]
    return inverse


def tcp_down_rotation(yaw_rad: float) -> np.ndarray:
    """TCP pointing straight down (tool z = -base z), tool x at ``yaw_rad`` about base z."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def wrap_symmetric(angle_rad: float, period_rad: float) -> float:
    """Angle folded into [-period/2, period/2): a box looks the same every 90 deg, a 12-gon every 30."""
    return float((angle_rad + period_rad / 2) % period_rad - period_rad / 2)
