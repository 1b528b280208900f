"""Digital-twin cloud processing: transform, crop to gripper + object region, pre-filter, farthest
point sampling, tactile merge. Vectorized numpy, no ROS."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


def pose_to_matrix(position: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from position + quaternion (x, y, z, w)."""
    transform = np.eye(4)
    transform[:3, :3] = Rotation.from_quat(quat_xyzw).as_matrix()
    transform[:3, 3] = position
    return transform


def transform_points(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to (N, 3) points (float32 in, float32 out)."""
    r, t = transform[:3, :3], transform[:3, 3]
    pts = points.astype(np.float32, copy=False)
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    out = np.empty((pts.shape[0], 3), dtype=np.float32)
    for row in range(3):  # column-wise multiply-adds: far faster than (N,3)@(3,3) matmul here
        out[:, row] = (
            x * np.float32(r[row, 0]) + y * np.float32(r[row, 1]) + z * np.float32(r[row, 2]) + np.float32(t[row])
        )
    return out


@dataclass(frozen=True)
class CropRegion:
    """Object region (an axis-aligned box in base) plus a sphere around the TCP (gripper region)."""

    box_min_m: np.ndarray
    box_max_m: np.ndarray
    gripper_radius_m: float

    @classmethod
    def from_lists(cls, box_min_m: list[float], box_max_m: list[float], gripper_radius_m: float) -> CropRegion:
        lo, hi = np.asarray(box_min_m, np.float32), np.asarray(box_max_m, np.float32)
        if lo.shape != (3,) or hi.shape != (3,) or (lo >= hi).any():
            raise ValueError(f"crop box must be 3-D with min < max, got {box_min_m} / {box_max_m}")
        return cls(lo, hi, float(gripper_radius_m))


def crop(points: np.ndarray, region: CropRegion, tcp_position_m: np.ndarray | None) -> np.ndarray:
    """Points inside the object box or within ``gripper_radius_m`` of the TCP."""
    keep = np.ones(points.shape[0], dtype=bool)
    for k in range(3):  # per column: (N,3).all(axis=1) reductions are slow for 3 columns
        column = points[:, k]
        keep &= (column >= region.box_min_m[k]) & (column <= region.box_max_m[k])
    if tcp_position_m is not None and region.gripper_radius_m > 0:
        tcp = np.asarray(tcp_position_m, np.float32)
        d2 = (points[:, 0] - tcp[0]) ** 2 + (points[:, 1] - tcp[1]) ** 2 + (points[:, 2] - tcp[2]) ** 2
        keep |= d2 <= region.gripper_radius_m**2
    return points[keep]


def voxel_prefilter(points: np.ndarray, voxel_m: float, max_points: int, seed: int = 0) -> np.ndarray:
    """One point per occupied voxel (the first), then a seeded random subset of at most ``max_points``."""
    if points.shape[0] == 0:
        return points
    if voxel_m > 0:
        keys = np.floor(points / voxel_m).astype(np.int64)
        keys -= keys.min(axis=0)
        dims = keys.max(axis=0) + 1
        flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
        _, first = np.unique(flat, return_index=True)
        points = points[np.sort(first)]
    if points.shape[0] > max_points:
        index = np.random.default_rng(seed).choice(points.shape[0], max_points, replace=False)
        points = points[np.sort(index)]
    return points


def farthest_point_sampling(points: np.ndarray, n_samples: int, start_index: int = 0) -> np.ndarray:
    """Indices of ``n_samples`` points chosen by iterative farthest point sampling.

    O(n_samples * N) vectorized over N. With fewer than ``n_samples`` points, every index is used
    and the rest repeat (cyclically), so the output size is always ``n_samples``; empty input gives
    an empty result.
    """
    n = points.shape[0]
    if n == 0 or n_samples <= 0:
        return np.zeros(0, dtype=np.int64)
    if n <= n_samples:
        return np.resize(np.arange(n), n_samples)
    x, y, z = (np.ascontiguousarray(points[:, k], dtype=np.float32) for k in range(3))
    chosen = np.empty(n_samples, dtype=np.int64)
    chosen[0] = start_index % n
    dist2 = np.full(n, np.inf, dtype=np.float32)
    d2, tmp = np.empty(n, np.float32), np.empty(n, np.float32)
    for i in range(n_samples):
        if i:
            chosen[i] = int(dist2.argmax())
        c = chosen[i]
        np.subtract(x, x[c], out=d2)
        np.multiply(d2, d2, out=d2)
        np.subtract(y, y[c], out=tmp)
        np.multiply(tmp, tmp, out=tmp)
        np.add(d2, tmp, out=d2)
        np.subtract(z, z[c], out=tmp)
        np.multiply(tmp, tmp, out=tmp)
        np.add(d2, tmp, out=d2)
        np.minimum(dist2, d2, out=dist2)
    return chosen


def policy_cloud(points: np.ndarray, n_samples: int, fallback_m: np.ndarray) -> np.ndarray:
    """Exactly ``n_samples`` points by FPS; an empty input yields ``n_samples`` copies of ``fallback_m``."""
    if points.shape[0] == 0:
        return np.tile(np.asarray(fallback_m, np.float32).reshape(1, 3), (n_samples, 1))
    return points[farthest_point_sampling(points, n_samples)]


def merge_pads(pad_points_base: list[np.ndarray]) -> np.ndarray:
    """Concatenate per-pad contact points (already in base)."""
    blocks = [np.asarray(p, np.float32).reshape(-1, 3) for p in pad_points_base]
    return np.concatenate(blocks) if blocks else np.zeros((0, 3), np.float32)
