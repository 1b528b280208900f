"""PointCloud2 conversions: hypothesis round trips over arbitrary layouts, and every malformed case."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sensor_msgs.msg import PointCloud2, PointField

from msgs_py import pointcloud2 as pc
from msgs_py.errors import MessageFormatError

BASE_TYPES = ["i1", "u1", "i2", "u2", "i4", "u4", "f4", "f8"]


@st.composite
def layouts(draw: st.DrawFn) -> tuple[np.dtype, int, bool]:
    n_fields = draw(st.integers(1, 5))
    names = draw(st.lists(st.sampled_from("xyzabcdefgh"), min_size=n_fields, max_size=n_fields, unique=True))
    formats, offsets, offset = [], [], 0
    for _ in names:
        base = np.dtype(draw(st.sampled_from(BASE_TYPES)))
        count = draw(st.sampled_from([1, 1, 1, 3]))
        offset += draw(st.integers(0, 3))  # arbitrary (unaligned) offsets
        formats.append(base if count == 1 else (base, (count,)))
        offsets.append(offset)
        offset += base.itemsize * count
    itemsize = offset + draw(st.integers(0, 8))  # padded point_step
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": itemsize})
    return dtype, draw(st.integers(0, 40)), draw(st.booleans())


def _random_points(dtype: np.dtype, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    raw = rng.integers(0, 256, size=n * dtype.itemsize, dtype=np.uint8)
    points = raw.view(dtype).copy()
    for name in dtype.names:
        if dtype[name].base.kind == "f":
            points[name] = rng.normal(size=points[name].shape)
    return points


@settings(max_examples=150, deadline=None)
@given(layout=layouts(), seed=st.integers(0, 2**31 - 1), rows=st.sampled_from([1, 2]))
def test_structured_round_trip_any_layout(layout: tuple[np.dtype, int, bool], seed: int, rows: int) -> None:
    dtype, n, bigendian = layout
    n -= n % rows
    points = _random_points(dtype, n, seed)
    msg = pc.structured_to_msg(points, "frame", 123, height=rows, is_bigendian=bigendian)
    assert msg.point_step == dtype.itemsize
    assert msg.height * msg.width == n
    back = pc.msg_to_structured(msg)
    assert back.shape == (n,)
    for name in dtype.names:
        np.testing.assert_array_equal(back[name].astype(dtype[name].base), points[name])


@settings(max_examples=100, deadline=None)
@given(
    xyz=st.integers(0, 300).flatmap(lambda n: st.lists(st.floats(-1e3, 1e3, width=32), min_size=3 * n, max_size=3 * n)),
    nan_every=st.integers(0, 5),
    dtype=st.sampled_from([np.float32, np.float64]),
    pad=st.integers(0, 12),
)
def test_xyz_round_trip_with_nan_policies(xyz: list[float], nan_every: int, dtype: type, pad: int) -> None:
    points = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    if nan_every and len(points):
        points[::nan_every, nan_every % 3] = np.nan
    itemsize = np.dtype(dtype).itemsize
    msg = pc.xyz_to_msg(points, "f", dtype=dtype, point_step=3 * itemsize + pad)
    finite = np.isfinite(points).all(axis=1)
    assert msg.is_dense == bool(finite.all())
    kept = pc.msg_to_xyz(msg, nan_policy="keep", dtype=np.float64)
    np.testing.assert_array_equal(kept, points.astype(dtype).astype(np.float64))
    dropped = pc.msg_to_xyz(msg, nan_policy="drop", dtype=np.float64)
    np.testing.assert_array_equal(dropped, points[finite].astype(dtype).astype(np.float64))
    if not finite.all():
        with pytest.raises(MessageFormatError, match="data"):
            pc.msg_to_xyz(msg, nan_policy="reject")


def test_ordered_cloud_with_row_padding_reads_back() -> None:
    points = np.arange(24, dtype=np.float32).reshape(8, 3)
    msg = pc.xyz_to_msg(points, "f")
    msg.height, msg.width = 2, 4
    rows = np.frombuffer(bytes(msg.data), np.uint8).reshape(2, 48)
    msg.row_step = 52
    msg.data = np.concatenate([rows, np.zeros((2, 4), np.uint8)], axis=1).tobytes()
    np.testing.assert_array_equal(pc.msg_to_xyz(msg), points)


def test_big_endian_cloud_from_another_machine() -> None:
    points = np.array([[1.5, -2.0, 3.25]], dtype=">f4")
    msg = PointCloud2(height=1, width=1, point_step=12, row_step=12, is_bigendian=True, is_dense=True)
    msg.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, n in enumerate("xyz")]
    msg.data = points.tobytes()
    np.testing.assert_array_equal(pc.msg_to_xyz(msg), [[1.5, -2.0, 3.25]])


def test_rgb_packing_round_trip() -> None:
    rgb = np.array([[255, 0, 10], [1, 2, 3]], dtype=np.uint8)
    msg = pc.xyz_fields_to_msg(np.zeros((2, 3)), {"rgb": pc.pack_rgb(rgb)}, "f")
    assert [f.name for f in msg.fields] == ["x", "y", "z", "rgb"]
    np.testing.assert_array_equal(pc.unpack_rgb(pc.msg_to_structured(msg)["rgb"]), rgb)


def _good() -> PointCloud2:
    return pc.xyz_to_msg(np.ones((4, 3)), "f")


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda m: setattr(m, "point_step", 8), "point_step"),
        (lambda m: setattr(m, "point_step", 0), "point_step"),
        (lambda m: setattr(m, "fields", []), "fields"),
        (lambda m: setattr(m, "fields", list(m.fields)[:2]), "fields"),  # no z
        (lambda m: setattr(m, "data", bytes(m.data)[:-1]), "data"),
        (lambda m: setattr(m, "row_step", 4), "row_step"),
        (lambda m: setattr(m, "width", 5), "row_step"),
        (lambda m: m.fields.__setitem__(0, PointField(name="x", offset=0, datatype=42, count=1)), "datatype"),
        (lambda m: m.fields.__setitem__(1, PointField(name="x", offset=4, datatype=7, count=1)), "name"),
        (lambda m: m.fields.__setitem__(2, PointField(name="z", offset=8, datatype=7, count=0)), "count"),
    ],
)
def test_malformed_cloud_names_the_field(mutate: object, field: str) -> None:
    msg = _good()
    mutate(msg)  # type: ignore[operator]
    with pytest.raises(MessageFormatError) as info:
        pc.msg_to_xyz(msg)
    assert field in info.value.field
    assert isinstance(info.value, ValueError)


def test_cloud_claiming_dense_with_nan_is_rejected_under_every_policy() -> None:
    points = np.ones((3, 3))
    points[1, 2] = np.nan
    msg = pc.xyz_to_msg(points, "f")
    msg.is_dense = True
    for policy in ("drop", "keep", "reject"):
        with pytest.raises(MessageFormatError, match="is_dense"):
            pc.msg_to_xyz(msg, nan_policy=policy)  # type: ignore[arg-type]


def test_empty_cloud_round_trips() -> None:
    msg = pc.xyz_to_msg(np.zeros((0, 3)), "f")
    assert pc.msg_to_xyz(msg).shape == (0, 3)
