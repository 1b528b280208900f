"""ROS-free core of twin_merger_node: camera + tactile clouds -> policy-ready clouds in base."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vtdp_ros.graph.cloud_ops import (
    CropRegion,
    crop,
    merge_pads,
    policy_cloud,
    pose_to_matrix,
    transform_points,
    voxel_prefilter,
)


@dataclass(frozen=True)
class MergerSettings:
    """Cropping and sampling settings (from the graph config)."""

    region: CropRegion
    n_visual: int
    n_tactile: int
    prefilter_max_points: int
    voxel_m: float


class TwinMerger:
    """Keeps the latest extrinsic, TCP and pad poses; turns clouds into fixed-size policy clouds."""

    def __init__(self, settings: MergerSettings) -> None:
        self.settings = settings
        self.T_base_camera: np.ndarray | None = None
        self.tcp_position_m: np.ndarray | None = None
        self.pad_pose: dict[str, np.ndarray] = {}
        self.pad_points: dict[str, tuple[int, np.ndarray]] = {}

    def set_camera_pose(self, position_m: np.ndarray, quat_xyzw: np.ndarray) -> None:
        self.T_base_camera = pose_to_matrix(position_m, quat_xyzw)

    def set_tcp(self, position_m: np.ndarray) -> None:
        self.tcp_position_m = np.asarray(position_m, np.float32)

    def set_pad_pose(self, side: str, position_m: np.ndarray, quat_xyzw: np.ndarray) -> None:
        self.pad_pose[side] = pose_to_matrix(position_m, quat_xyzw)

    def visual(self, points_camera: np.ndarray, seed: int = 0) -> np.ndarray | None:
        """(n_visual, 3) base-frame cloud, or None until the camera extrinsic is known."""
        if self.T_base_camera is None:
            return None
        s = self.settings
        base = transform_points(self.T_base_camera, points_camera)
        cropped = crop(base, s.region, self.tcp_position_m)
        cropped = voxel_prefilter(cropped, s.voxel_m, s.prefilter_max_points, seed=seed)
        fallback = (
            self.tcp_position_m if self.tcp_position_m is not None else (s.region.box_min_m + s.region.box_max_m) / 2
        )
        return policy_cloud(cropped, s.n_visual, fallback)

    def add_pad_points(self, side: str, stamp_ns: int, points_pad: np.ndarray) -> np.ndarray | None:
        """Store one pad's contact cloud; when every pad has a cloud of this stamp, the merged
        (n_tactile, 3) base-frame cloud (None otherwise, or while a pad pose is unknown)."""
        self.pad_points[side] = (stamp_ns, np.asarray(points_pad, np.float32))
        if len(self.pad_points) < 2 or len({stamp for stamp, _ in self.pad_points.values()}) != 1:
            return None
        if set(self.pad_pose) < set(self.pad_points):
            return None
        blocks = [transform_points(self.pad_pose[k], pts) for k, (_, pts) in sorted(self.pad_points.items())]
        merged = merge_pads(blocks)
        fallback = np.mean([self.pad_pose[k][:3, 3] for k in sorted(self.pad_points)], axis=0)
        return policy_cloud(merged, self.settings.n_tactile, fallback)
