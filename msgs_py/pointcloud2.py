"""Vectorized numpy <-> sensor_msgs/PointCloud2.

Handles arbitrary fields, offsets and datatypes (with ``count`` > 1), padded ``point_step`` and
``row_step``, both endiannesses and ``is_dense``. Reading never loops over points: the byte buffer
is viewed through a structured dtype built from the message's field table.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField

from msgs_py.errors import MessageFormatError
from msgs_py.stamps import make_header

# PointField datatype constants -> numpy base type (native order; byte order applied per message)
DATATYPE_TO_DTYPE: dict[int, np.dtype] = {
    PointField.INT8: np.dtype("i1"),
    PointField.UINT8: np.dtype("u1"),
    PointField.INT16: np.dtype("i2"),
    PointField.UINT16: np.dtype("u2"),
    PointField.INT32: np.dtype("i4"),
    PointField.UINT32: np.dtype("u4"),
    PointField.FLOAT32: np.dtype("f4"),
    PointField.FLOAT64: np.dtype("f8"),
}
DTYPE_TO_DATATYPE: dict[str, int] = {dt.str[1:]: code for code, dt in DATATYPE_TO_DTYPE.items()}

NanPolicy = Literal["drop", "keep", "reject"]


def fields_to_dtype(fields: list[PointField], point_step: int, is_bigendian: bool) -> np.dtype:
    """Structured dtype of one point; validates the field table against ``point_step``."""
    if not fields:
        raise MessageFormatError("fields", "no fields")
    if point_step <= 0:
        raise MessageFormatError("point_step", f"must be > 0, got {point_step}")
    order = ">" if is_bigendian else "<"
    names, formats, offsets = [], [], []
    for i, field in enumerate(fields):
        if field.datatype not in DATATYPE_TO_DTYPE:
            raise MessageFormatError(f"fields[{i}].datatype", f"unknown datatype {field.datatype}")
        if not field.name:
            raise MessageFormatError(f"fields[{i}].name", "empty name")
        if field.name in names:
            raise MessageFormatError(f"fields[{i}].name", f"duplicate field '{field.name}'")
        count = int(field.count)
        if count < 1:
            raise MessageFormatError(f"fields[{i}].count", f"must be >= 1, got {count}")
        base = DATATYPE_TO_DTYPE[field.datatype].newbyteorder(order)
        if field.offset + base.itemsize * count > point_step:
            raise MessageFormatError(
                "point_step",
                f"{point_step} too small for field '{field.name}' (offset {field.offset}, "
                f"{base.itemsize * count} bytes)",
            )
        names.append(field.name)
        formats.append(base if count == 1 else (base, (count,)))
        offsets.append(int(field.offset))
    try:
        return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})
    except (ValueError, TypeError) as error:  # e.g. point_step >= 2**31: numpy itemsizes are C ints
        raise MessageFormatError("point_step", f"{point_step} is not a usable point size ({error})") from None


def _check_geometry(msg: PointCloud2) -> None:
    height, width = int(msg.height), int(msg.width)
    if height < 0 or width < 0:
        raise MessageFormatError("height/width", f"negative size {height}x{width}")
    if msg.row_step < width * msg.point_step:
        raise MessageFormatError("row_step", f"{msg.row_step} < width*point_step = {width * msg.point_step}")
    expected = msg.row_step * height
    if len(msg.data) != expected:
        raise MessageFormatError("data", f"{len(msg.data)} bytes, row_step*height says {expected}")


def msg_to_structured(msg: PointCloud2) -> np.ndarray:
    """All points as a flat structured array (a view where possible; native byte order not forced)."""
    dtype = fields_to_dtype(list(msg.fields), int(msg.point_step), bool(msg.is_bigendian))
    _check_geometry(msg)
    height, width = int(msg.height), int(msg.width)
    if height * width == 0:
        return np.zeros(0, dtype=dtype)
    buffer = np.frombuffer(msg.data, dtype=np.uint8)
    grid = np.ndarray(
        shape=(height, width), dtype=dtype, buffer=buffer, offset=0, strides=(msg.row_step, msg.point_step)
    )
    return grid.reshape(-1) if grid.flags.c_contiguous else grid.copy().reshape(-1)


def _finite_rows(array: np.ndarray) -> np.ndarray:
    return np.isfinite(array).all(axis=1) if array.ndim == 2 else np.isfinite(array)


def msg_to_xyz(msg: PointCloud2, nan_policy: NanPolicy = "drop", dtype: np.dtype | type = np.float32) -> np.ndarray:
    """(N, 3) array of x, y, z.

    ``nan_policy``: ``drop`` removes points with a non-finite coordinate, ``keep`` returns them,
    ``reject`` raises. A cloud that claims ``is_dense`` but holds non-finite points always raises.
    """
    return msg_to_fields(msg, ("x", "y", "z"), nan_policy=nan_policy, dtype=dtype)


def msg_to_fields(
    msg: PointCloud2,
    names: tuple[str, ...],
    nan_policy: NanPolicy = "drop",
    dtype: np.dtype | type = np.float32,
) -> np.ndarray:
    """(N, len(names)) array of the named scalar fields; NaN checks apply to every named field."""
    structured = msg_to_structured(msg)
    available = structured.dtype.names or ()
    for name in names:
        if name not in available:
            raise MessageFormatError("fields", f"missing field '{name}' (has {list(available)})")
        if structured.dtype[name].shape != ():
            raise MessageFormatError("fields", f"field '{name}' has count > 1")
    out = np.empty((structured.shape[0], len(names)), dtype=dtype)
    for column, name in enumerate(names):
        out[:, column] = structured[name]
    if out.dtype.kind == "f" and not np.isfinite(out).all():  # flat check first: fast when clean
        finite = np.ones(out.shape[0], dtype=bool)
        for column in range(out.shape[1]):
            finite &= np.isfinite(out[:, column])
        if not finite.all():
            bad = int((~finite).sum())
            if msg.is_dense:
                raise MessageFormatError("is_dense", f"cloud claims dense but has {bad} non-finite points")
            if nan_policy == "reject":
                raise MessageFormatError("data", f"{bad} points with non-finite coordinates")
            if nan_policy == "drop":
                out = out[finite]
            elif nan_policy != "keep":
                raise ValueError(f"nan_policy must be drop, keep or reject, got {nan_policy!r}")
    return out


def structured_to_msg(
    points: np.ndarray,
    frame_id: str,
    stamp_ns: int = 0,
    height: int = 1,
    is_bigendian: bool = False,
) -> PointCloud2:
    """PointCloud2 from a structured array (arbitrary scalar or fixed-count fields and offsets)."""
    if points.dtype.names is None:
        raise ValueError("structured_to_msg needs a structured array; use xyz_to_msg for (N, 3)")
    count = points.shape[0] if points.ndim == 1 else int(np.prod(points.shape))
    if count % max(height, 1) != 0:
        raise ValueError(f"{count} points do not fill {height} rows")
    order = ">" if is_bigendian else "<"
    fields = []
    target_formats = []
    for name in points.dtype.names:
        field_dtype, offset = points.dtype.fields[name][:2]
        base = field_dtype.base
        key = base.str[1:]
        if key not in DTYPE_TO_DATATYPE:
            raise ValueError(f"field '{name}': dtype {base} has no PointField datatype")
        n = int(np.prod(field_dtype.shape)) if field_dtype.shape else 1
        fields.append(PointField(name=name, offset=int(offset), datatype=DTYPE_TO_DATATYPE[key], count=n))
        target = base.newbyteorder(order)
        target_formats.append(target if n == 1 else (target, field_dtype.shape))
    target_dtype = np.dtype(
        {
            "names": list(points.dtype.names),
            "formats": target_formats,
            "offsets": [points.dtype.fields[n][1] for n in points.dtype.names],
            "itemsize": points.dtype.itemsize,
        }
    )
    flat = np.ascontiguousarray(points.reshape(-1)).astype(target_dtype, copy=False)
    finite = True
    for name in points.dtype.names:
        if points.dtype[name].base.kind == "f" and not np.isfinite(flat[name]).all():
            finite = False
            break
    msg = PointCloud2()
    msg.header = make_header(frame_id, stamp_ns)
    msg.height = int(height)
    msg.width = count // max(height, 1)
    msg.fields = fields
    msg.is_bigendian = bool(is_bigendian)
    msg.point_step = int(target_dtype.itemsize)
    msg.row_step = msg.point_step * msg.width
    msg.data = flat.tobytes()
    msg.is_dense = finite
    return msg


def xyz_to_msg(
    xyz: np.ndarray,
    frame_id: str,
    stamp_ns: int = 0,
    dtype: np.dtype | type = np.float32,
    point_step: int | None = None,
) -> PointCloud2:
    """Unordered PointCloud2 with x, y, z (float32 by default) from an (N, 3) array."""
    xyz = np.asarray(xyz)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"xyz must be (N, 3), got {xyz.shape}")
    base = np.dtype(dtype)
    step = point_step if point_step is not None else 3 * base.itemsize
    if step == 3 * base.itemsize:
        structured = (
            np.ascontiguousarray(xyz, dtype=base)
            .view(
                np.dtype(
                    {
                        "names": ["x", "y", "z"],
                        "formats": [base] * 3,
                        "offsets": [0, base.itemsize, 2 * base.itemsize],
                    }
                )
            )
            .reshape(-1)
        )
    else:
        layout = np.dtype(
            {
                "names": ["x", "y", "z"],
                "formats": [base] * 3,
                "offsets": [0, base.itemsize, 2 * base.itemsize],
                "itemsize": step,
            }
        )
        structured = np.zeros(xyz.shape[0], dtype=layout)
        structured["x"], structured["y"], structured["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    return structured_to_msg(structured, frame_id, stamp_ns)


def xyz_fields_to_msg(xyz: np.ndarray, extra: dict[str, np.ndarray], frame_id: str, stamp_ns: int = 0) -> PointCloud2:
    """PointCloud2 with float32 x, y, z plus extra scalar fields (e.g. ``rgb`` packed float32)."""
    xyz = np.asarray(xyz)
    names = ["x", "y", "z", *extra]
    formats = [np.float32] * 3 + [np.asarray(v).dtype for v in extra.values()]
    structured = np.empty(xyz.shape[0], dtype=np.dtype({"names": names, "formats": formats}))
    structured["x"], structured["y"], structured["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    for name, values in extra.items():
        structured[name] = values
    return structured_to_msg(structured, frame_id, stamp_ns)


def pack_rgb(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 -> float32 with the 0x00RRGGBB bit pattern (PCL / realsense-ros convention)."""
    rgb = np.asarray(rgb, dtype=np.uint32)
    packed = (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]
    return packed.astype(np.uint32).view(np.float32)


def unpack_rgb(packed: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pack_rgb`."""
    bits = np.ascontiguousarray(packed, dtype=np.float32).view(np.uint32)
    return np.stack([(bits >> 16) & 255, (bits >> 8) & 255, bits & 255], axis=1).astype(np.uint8)
