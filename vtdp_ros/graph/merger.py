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
    """Keeps the latest extrinsic, TCP and pad poses; turns clouds into fixed-size policy clouds.

    Pads pair by stamp within ``pair_tolerance_ns`` (0: equal stamps, as the simulation stamps both pads; on
    hardware two USB sensors are a few ms apart). With ``pose_by_stamp`` each pad's cloud takes the pad pose
    whose stamp is nearest to the cloud's, within the same tolerance (equal in simulation); without it, the
    newest pose (kinematics publishing at its own rate)."""

    def __init__(self, settings: MergerSettings, n_pads: int = 2, pose_by_stamp: bool = True,
                 pair_tolerance_ns: int = 0) -> None:
        if pair_tolerance_ns < 0:
            raise ValueError(f"pair_tolerance_ns must be >= 0, got {pair_tolerance_ns}")
        self.settings = settings
        self.T_base_camera: np.ndarray | None = None
        self.tcp_position_m: np.ndarray | None = None
        self.pad_pose: dict[str, np.ndarray] = {}
        # entries in arrival order: {"stamps": {side: ns}, "points": {side: (N, 3)}}
        self._pending: list[dict[str, dict]] = []
        self._poses: dict[str, list[tuple[int, np.ndarray]]] = {}  # per side: (stamp, pose), arrival order
        self.n_pads = n_pads
        self.pose_by_stamp = pose_by_stamp
        self.pair_tolerance_ns = int(pair_tolerance_ns)
        self.max_pending = 64  # clouds waiting for their other pad / poses (2.5 s at 25 Hz)
        self.merged_stamp_ns: int | None = None  # stamp of the last merged tactile cloud (its newest pad's)
        self.arm_twin = None  # an object with arm_points_base(): the twin arm replaces the real one
        self.arm_margin_m = 0.01

    def set_camera_pose(self, position_m: np.ndarray, quat_xyzw: np.ndarray) -> None:
        self.T_base_camera = pose_to_matrix(position_m, quat_xyzw)

    def set_tcp(self, position_m: np.ndarray) -> None:
        self.tcp_position_m = np.asarray(position_m, np.float32)

    def set_pad_pose(
        self, side: str, position_m: np.ndarray, quat_xyzw: np.ndarray, stamp_ns: int | None = None
    ) -> np.ndarray | None:
        """Newest pose of a pad (base frame); may complete a waiting tactile cloud."""
        self.pad_pose[side] = pose_to_matrix(position_m, quat_xyzw)
        if stamp_ns is None:
            return None
        history = self._poses.setdefault(side, [])
        history.append((int(stamp_ns), self.pad_pose[side]))
        del history[: max(0, len(history) - self.max_pending)]
        for entry in list(self._pending):
            if side in entry["points"]:
                merged = self._try_merge(entry)
                if merged is not None:
                    return merged
        return None

    def visual(self, points_camera: np.ndarray, seed: int = 0, keep: np.ndarray | None = None) -> np.ndarray | None:
        """(n_visual, 3) base-frame cloud, or None until the camera extrinsic is known.

        ``keep``: a mask over the points (the colour threshold); with an ``arm_twin`` set, the real points near
        the twin arm are replaced by the twin's rendered ones before the crop."""
        if self.T_base_camera is None:
            return None
        s = self.settings
        points = points_camera if keep is None else points_camera[keep]
        base = transform_points(self.T_base_camera, points)
        if self.arm_twin is not None:
            from vtdp_ros.real.twin import replace_arm_points

            base = replace_arm_points(base, self.arm_twin.arm_points_base(), self.arm_margin_m)
        cropped = crop(base, s.region, self.tcp_position_m)
        cropped = voxel_prefilter(cropped, s.voxel_m, s.prefilter_max_points, seed=seed)
        fallback = (
            self.tcp_position_m if self.tcp_position_m is not None else (s.region.box_min_m + s.region.box_max_m) / 2
        )
        return policy_cloud(cropped, s.n_visual, fallback)

    def add_pad_points(self, side: str, stamp_ns: int, points_pad: np.ndarray) -> np.ndarray | None:
        """Store one pad's contact cloud (pad frame); returns the merged (n_tactile, 3) base-frame cloud once
        every pad's cloud of this stamp (within the tolerance) and their poses are in, else None. Topics of the
        pads may arrive interleaved; a cloud that never completes is dropped once ``max_pending`` newer ones
        wait."""
        stamp_ns = int(stamp_ns)
        best, best_gap = None, None
        for entry in self._pending:  # the waiting cloud of the other pad(s) nearest in time
            if side in entry["stamps"]:
                continue
            gap = max(abs(stamp_ns - t) for t in entry["stamps"].values())
            if gap <= self.pair_tolerance_ns and (best_gap is None or gap < best_gap):
                best, best_gap = entry, gap
        if best is None:
            best = {"stamps": {}, "points": {}}
            self._pending.append(best)
            del self._pending[: max(0, len(self._pending) - self.max_pending)]  # the oldest (sim time restarts)
        best["stamps"][side] = stamp_ns
        best["points"][side] = np.asarray(points_pad, np.float32)
        return self._try_merge(best)

    def _pose_for(self, side: str, stamp_ns: int) -> tuple[np.ndarray | None, int]:
        """The pose for a cloud of ``stamp_ns`` and its index in the side's history (-1: the newest pose)."""
        if not self.pose_by_stamp:
            return self.pad_pose.get(side), -1
        best, best_gap, best_index = None, None, -1
        history = self._poses.get(side, [])
        for index in range(len(history) - 1, -1, -1):  # newest first: equal gaps take the newest
            gap = abs(history[index][0] - stamp_ns)
            if gap <= self.pair_tolerance_ns and (best_gap is None or gap < best_gap):
                best, best_gap, best_index = history[index][1], gap, index
        return best, best_index

    def _try_merge(self, entry: dict[str, dict]) -> np.ndarray | None:
        if not any(e is entry for e in self._pending) or len(entry["points"]) < self.n_pads:
            return None
        found = {side: self._pose_for(side, stamp) for side, stamp in entry["stamps"].items()}
        if any(pose is None for pose, _ in found.values()):
            return None
        poses = {side: pose for side, (pose, _) in found.items()}
        for side, (_, index) in found.items():  # the used pose and those that arrived before it are spent: after a
            if index >= 0:  # lockstep reset sim time restarts, and an old episode's pose must not pair with a new stamp
                del self._poses[side][: index + 1]
        # drop this entry and every entry begun before it: by arrival, not by stamp value, because a lockstep
        # reset restarts sim time and the next episode's first stamps are smaller than the last ones
        index = next(i for i, e in enumerate(self._pending) if e is entry)
        del self._pending[: index + 1]
        sides = sorted(entry["points"])
        merged = merge_pads([transform_points(poses[k], entry["points"][k]) for k in sides])
        fallback = np.mean([poses[k][:3, 3] for k in sides], axis=0)
        self.merged_stamp_ns = max(entry["stamps"].values())
        return policy_cloud(merged, self.settings.n_tactile, fallback)
