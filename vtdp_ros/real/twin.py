"""The digital twin of the UR5 (ROS-free core of twin_merger_node's arm replacement) and the camera calibration.

The D415 sees the real arm poorly (thin, dark, specular links: holes and flying pixels). As in the paper, a
PyBullet twin of the arm follows the measured joint states, its depth cloud is rendered from the calibrated camera
pose with the real camera's intrinsics (the sim's open3d ray caster over the same URDF), the real points near the
twin arm are removed and the twin's points are merged in. A colour threshold can drop background points, and the
merger's workspace crop follows.

Camera calibration: the camera-to-base transform T_base_camera by a least-squares rigid fit (Kabsch) of points
seen in the camera (a marker on the TCP, in camera_depth_optical_frame) to the same points in base (the TCP
positions the robot reports), stored in a YAML file (config/calibration/camera.yaml).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from sim_bridge.validation import ConfigError, check_keys, load_yaml_file, mapping, number_list, require_key


# ---- arm replacement (numpy / scipy only) ----------------------------------------------------------------
def replace_arm_points(scene_base: np.ndarray, arm_base: np.ndarray, margin_m: float) -> np.ndarray:
    """The scene cloud (base) without its points within ``margin_m`` of the twin arm's points, plus those."""
    scene = np.asarray(scene_base, np.float32).reshape(-1, 3)
    arm = np.asarray(arm_base, np.float32).reshape(-1, 3)
    if len(arm) == 0:
        return scene
    if len(scene):
        distance, _ = cKDTree(arm).query(scene, k=1, distance_upper_bound=float(margin_m))
        scene = scene[~np.isfinite(distance)]  # no arm point within the margin: inf
    return np.concatenate([scene, arm])


def colour_keep_mask(rgb: np.ndarray, drop_min: Sequence[float], drop_max: Sequence[float]) -> np.ndarray:
    """True for points whose colour is outside the box [drop_min, drop_max] (per channel, 0-255): a background
    colour range (a table mat, a backdrop) to threshold away. Empty bounds keep everything."""
    rgb = np.asarray(rgb)
    if len(drop_min) == 0 and len(drop_max) == 0:
        return np.ones(len(rgb), bool)
    lo, hi = np.asarray(drop_min, float), np.asarray(drop_max, float)
    if lo.shape != (3,) or hi.shape != (3,) or (lo > hi).any():
        raise ValueError(f"colour drop box must be two RGB triples with min <= max, got {list(lo)} / {list(hi)}")
    inside = np.ones(len(rgb), bool)
    for k in range(3):
        inside &= (rgb[:, k] >= lo[k]) & (rgb[:, k] <= hi[k])
    return ~inside


# ---- the PyBullet twin -----------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class CameraModel:
    """Pinhole intrinsics (px) and image size of the real depth stream."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int


class ArmTwin:
    """A UR5 + gripper in its own PyBullet DIRECT world (no table, no objects), posed from joint states and seen
    by a noise-free D415 model at the calibrated pose."""

    def __init__(self, T_base_camera: np.ndarray, camera: CameraModel | None = None) -> None:
        import pybullet as p

        from sim_bridge.camera import D415Sim
        from sim_bridge.config import load_cell_config
        from sim_bridge.robot import UR5TactileGripper

        config = load_cell_config()
        self._p = p
        self._camera_class = D415Sim
        self._d415 = dataclasses.replace(config.sensors.d415, noise={**config.sensors.d415.noise, "enabled": False})
        self.client = p.connect(p.DIRECT)
        self.robot = UR5TactileGripper(self.client, config.robot, config.sensors.gelsight_mini)
        self.joint_names = list(self.robot.joint_names)
        self.camera_model: CameraModel | None = None
        self.camera = _PosedCamera(D415Sim, self.client, self._d415, np.asarray(T_base_camera, float))
        if camera is not None:
            self.set_camera_model(camera)

    def set_camera_model(self, camera: CameraModel) -> None:
        """Render with the real depth stream's intrinsics and size (e.g. from its camera_info)."""
        if min(camera.fx, camera.fy) <= 0 or min(camera.width, camera.height) <= 0:
            raise ValueError(f"camera model needs fx, fy, width, height > 0, got {camera}")
        d415 = dataclasses.replace(
            self._d415, profile={**self._d415.profile, "width": int(camera.width), "height": int(camera.height)},
            intrinsics={"fx": camera.fx, "fy": camera.fy, "cx": camera.cx, "cy": camera.cy})
        self.camera = _PosedCamera(self._camera_class, self.client, d415, self.camera.sim.T_base_camera)
        self.camera_model = camera

    def set_state(self, joint_positions_rad: Sequence[float], gripper_width_m: float | None = None) -> None:
        """Pose the twin (UR joint order of sim_bridge's robot config; the width splits over both fingers)."""
        q = np.asarray(joint_positions_rad, float)
        if q.shape != (len(self.robot.arm_joints),) or not np.isfinite(q).all():
            raise ValueError(f"joint positions: expected {len(self.robot.arm_joints)} finite values, got {q}")
        for joint, value in zip(self.robot.arm_joints, q, strict=True):
            self._p.resetJointState(self.robot.body_id, joint, float(value), 0.0, physicsClientId=self.client)
        if gripper_width_m is not None and math.isfinite(gripper_width_m):
            for joint in self.robot.finger_joints:
                self._p.resetJointState(self.robot.body_id, joint, float(gripper_width_m) / 2.0, 0.0,
                                        physicsClientId=self.client)

    def arm_points_base(self) -> np.ndarray:
        """(N, 3) float32 base-frame points of the twin arm as the camera sees it (one per pixel hit)."""
        frame = self.camera.sim.capture()
        T = frame.T_base_camera
        return (frame.points_camera @ T[:3, :3].T + T[:3, 3]).astype(np.float32)

    def set_camera_pose(self, T_base_camera: np.ndarray) -> None:
        self.camera.set_pose(np.asarray(T_base_camera, float))

    def close(self) -> None:
        if self.client is not None:
            self._p.disconnect(physicsClientId=self.client)
            self.client = None


class _PosedCamera:
    """The sim's D415 model at an arbitrary pose (the sim mounts it by position + look-at point; a calibrated
    pose may also roll)."""

    def __init__(self, camera_class: Any, client: int, config: Any, T_base_camera: np.ndarray) -> None:
        self.sim = camera_class(client, config, np.random.default_rng(0))
        self.set_pose(T_base_camera)

    def set_pose(self, T_base_camera: np.ndarray) -> None:
        import open3d as o3d

        sim = self.sim
        k = sim.intrinsics
        sim.T_base_camera = np.array(T_base_camera, float)
        u, v = np.meshgrid(np.arange(k.width) + 0.5, np.arange(k.height) + 0.5)
        dirs_camera = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], axis=-1)
        dirs_base = dirs_camera.reshape(-1, 3) @ sim.T_base_camera[:3, :3].T
        origins = np.broadcast_to(sim.T_base_camera[:3, 3], dirs_base.shape)
        # the same ray layout D415Sim builds for its mount (unit z in the optical frame: t_hit = depth)
        sim._rays = o3d.core.Tensor(np.concatenate([origins, dirs_base], axis=1).astype(np.float32))


# ---- camera calibration ----------------------------------------------------------------------------------
def kabsch(points_camera: np.ndarray, points_base: np.ndarray) -> tuple[np.ndarray, float]:
    """The rigid T_base_camera minimising sum |T p_camera - p_base|^2, and its RMS residual (m).

    At least 3 non-collinear pairs; a degenerate set is a ValueError."""
    a = np.asarray(points_camera, float)
    b = np.asarray(points_base, float)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise ValueError(f"point pairs must be two (N, 3) arrays of the same N, got {a.shape} / {b.shape}")
    if len(a) < 3:
        raise ValueError(f"need at least 3 point pairs, got {len(a)}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("point pairs contain NaN or inf")
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    h = (a - ca).T @ (b - cb)
    singular = np.linalg.svd(a - ca, compute_uv=False)
    if singular[1] < 1e-3 * max(singular[0], 1e-12):
        raise ValueError("the camera points are (nearly) collinear: move the TCP to points spread in 3-D")
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = cb - rotation @ ca
    residual = (a @ rotation.T + transform[:3, 3]) - b
    return transform, float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))


def write_camera_calibration(path: str | Path, T_base_camera: np.ndarray, rms_m: float, n_pairs: int) -> Path:
    import yaml

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    quat = Rotation.from_matrix(T_base_camera[:3, :3]).as_quat()
    data = {
        "frame": "camera_depth_optical_frame in base",
        "position_m": [round(float(v), 6) for v in T_base_camera[:3, 3]],
        "quat_xyzw": [round(float(v), 8) for v in quat],
        "rms_residual_m": round(float(rms_m), 6),
        "pairs": int(n_pairs),
    }
    path.write_text("# T_base_camera from `vtdp calibrate camera` (Kabsch fit of marker points)\n"
                    + yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def load_camera_calibration(path: str | Path) -> np.ndarray:
    """T_base_camera (4 x 4) from a calibration file; a bad file is a ConfigError naming the key."""
    label = Path(path).name
    data = load_yaml_file(path)
    check_keys(data, ("frame", "position_m", "quat_xyzw", "rms_residual_m", "pairs"), label)
    position = number_list(require_key(data, "position_m", label), f"{label}: position_m", length=3)
    quat = np.asarray(number_list(require_key(data, "quat_xyzw", label), f"{label}: quat_xyzw", length=4), float)
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > 1e-3:
        raise ConfigError(f"{label}: quat_xyzw: expected a unit quaternion, got norm {norm:.4f}")
    transform = np.eye(4)
    transform[:3, :3] = Rotation.from_quat(quat / norm).as_matrix()
    transform[:3, 3] = position
    return transform


def read_point_pairs(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Pairs from a YAML file: ``pairs: [{camera_m: [x, y, z], base_m: [x, y, z]}, ...]``."""
    label = Path(path).name
    data = load_yaml_file(path)
    pairs = data.get("pairs")
    if not isinstance(pairs, list) or not pairs:
        raise ConfigError(f"{label}: pairs: expected a non-empty list of {{camera_m, base_m}}")
    camera, base = [], []
    for index, pair in enumerate(pairs):
        where = f"{label}: pairs[{index}]"
        pair = mapping(pair, where)
        check_keys(pair, ("camera_m", "base_m"), where)
        camera.append(number_list(pair.get("camera_m"), f"{where}.camera_m", length=3))
        base.append(number_list(pair.get("base_m"), f"{where}.base_m", length=3))
    return np.asarray(camera, float), np.asarray(base, float)
