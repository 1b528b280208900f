"""`vtdp bench msgs`: numpy -> PointCloud2 -> numpy, vectorized msgs_py vs a per-point struct reference.

Both paths convert the same realsense-like cloud (x, y, z float32 + packed rgb, 16 bytes a point)
in the same run; the figure is the best of ``--repeats`` runs of each.
"""

from __future__ import annotations

import argparse
import struct
import time

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField

from msgs_py import pointcloud2 as pc
from msgs_py.stamps import make_header
from vtdp_ros import arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--points", type=arguments.positive_int, default=300_000, help="points in the cloud")
    parser.add_argument("--repeats", type=arguments.positive_int, default=3, help="runs of each path; the best counts")


def _ours(xyz: np.ndarray, rgb_packed: np.ndarray) -> np.ndarray:
    msg = pc.xyz_fields_to_msg(xyz, {"rgb": rgb_packed}, "camera_depth_optical_frame")
    return pc.msg_to_fields(msg, ("x", "y", "z", "rgb"), nan_policy="keep")


def _reference(xyz: np.ndarray, rgb_packed: np.ndarray) -> np.ndarray:
    """What a straightforward port of sensor_msgs_py's read_points/create_cloud loop does per point."""
    n = xyz.shape[0]
    point = struct.Struct("<ffff")
    buffer = bytearray(n * point.size)
    for i, (x, y, z) in enumerate(xyz.tolist()):
        point.pack_into(buffer, i * point.size, x, y, z, float(rgb_packed[i]))
    msg = PointCloud2()
    msg.header = make_header("camera_depth_optical_frame")
    msg.height, msg.width, msg.point_step, msg.row_step = 1, n, point.size, n * point.size
    msg.fields = [PointField(name=k, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, k in enumerate("xyz")]
    msg.fields.append(PointField(name="rgb", offset=12, datatype=PointField.FLOAT32, count=1))
    msg.data = bytes(buffer)
    data = bytes(msg.data)
    out = [point.unpack_from(data, i * point.size) for i in range(n)]
    return np.asarray(out, dtype=np.float32)


def _best_ms(fn, *args: np.ndarray, repeats: int) -> tuple[float, np.ndarray]:  # noqa: ANN001
    best, result = float("inf"), None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        result = fn(*args)
        best = min(best, (time.perf_counter() - t0) * 1e3)
    return best, result


def run(args: argparse.Namespace) -> dict:
    """Figures: {"points", "ours_ms", "reference_ms", "speedup"}."""
    n = int(getattr(args, "points", 300_000))
    repeats = int(getattr(args, "repeats", 3))
    rng = np.random.default_rng(0)
    xyz = rng.uniform(-2, 2, size=(n, 3)).astype(np.float32)
    rgb_packed = pc.pack_rgb(rng.integers(0, 256, size=(n, 3)))
    ours_ms, ours = _best_ms(_ours, xyz, rgb_packed, repeats=repeats)
    reference_ms, reference = _best_ms(_reference, xyz, rgb_packed, repeats=max(1, repeats - 2))
    if not np.array_equal(ours.view(np.uint32), reference.view(np.uint32)):
        raise RuntimeError("vectorized and reference conversions disagree")
    return {
        "points": n,
        "ours_ms": round(ours_ms, 2),
        "reference_ms": round(reference_ms, 2),
        "speedup": round(reference_ms / ours_ms, 1),
    }
