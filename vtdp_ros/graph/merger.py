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

    def __init__(self, settings: MergerSettings, n_pads: int = 2, pose_by_stamp: bool = True) -> None:
        self.settings = settings
        self.T_base_camera: np.ndarray | None = None
        self.tcp_position_m: np.ndarray | None = None
        self.pad_pose: dict[str, np.ndarray] = {}
        self._pending: dict[int, dict[str, dict[str, np.ndarray]]] = {}
        self.n_pads = n_pads
        self.pose_by_stamp = pose_by_stamp
        self.max_pending = 64  # stamps waiting for their other pad / poses (2.5 s at 25 Hz)

    def set_camera_pose(self, position_m: np.ndarray, quat_xyzw: np.ndarray) -> None:
        self.T_base_camera = pose_to_matrix(position_m, quat_xyzw)

    def set_tcp(self, position_m: np.ndarray) -> None:
        self.tcp_position_m = np.asarray(position_m, np.float32)

    def set_pad_pose(
        self, side: str, position_m: np.ndarray, quat_xyzw: np.ndarray, stamp_ns: int | None = None
    ) -> np.ndarray | None:
        """Newest pose of a pad (base frame); may complete the tactile cloud of ``stamp_ns``."""
        self.pad_pose[side] = pose_to_matrix(position_m, quat_xyzw)
        if stamp_ns is None:
            return None
        self._entry(stamp_ns)["poses"][side] = self.pad_pose[side]
        return self._try_merge(stamp_ns)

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
        """Store one pad's contact cloud (pad frame); returns the merged (n_tactile, 3) base-frame
        cloud once every pad's cloud of this stamp (and, with ``pose_by_stamp``, every pad's pose of
        this stamp) is in, else None. Topics of the pads may arrive interleaved; a stamp that never
        completes is dropped once ``max_pending`` newer ones wait."""
        self._entry(stamp_ns)["points"][side] = np.asarray(points_pad, np.float32)
        return self._try_merge(stamp_ns)

    def _entry(self, stamp_ns: int) -> dict[str, dict[str, np.ndarray]]:
        entry = self._pending.setdefault(stamp_ns, {"points": {}, "poses": {}})
        while len(self._pending) > self.max_pending:
            self._pending.pop(next(iter(self._pending)))  # the oldest entry (sim time restarts at a reset)
        return entry

    def _try_merge(self, stamp_ns: int) -> np.ndarray | None:
        entry = self._pending.get(stamp_ns)
        if entry is None or len(entry["points"]) < self.n_pads:
            return None
        poses = entry["poses"] if self.pose_by_stamp else self.pad_pose
        if any(side not in poses for side in entry["points"]):
            return None
        # drop this stamp and every entry begun before it: by arrival, not by stamp value, because a lockstep
        # reset restarts sim time and the next episode's first stamps are smaller than the last ones
        for stamp in list(self._pending)[: list(self._pending).index(stamp_ns) + 1]:
            del self._pending[stamp]
        sides = sorted(entry["points"])
        merged = merge_pads([transform_points(poses[k], entry["points"][k]) for k in sides])
        fallback = np.mean([poses[k][:3, 3] for k in sides], axis=0)
        return policy_cloud(merged, self.settings.n_tactile, fallback)
