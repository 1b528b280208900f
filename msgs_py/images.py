"""Vectorized numpy <-> sensor_msgs/Image (16UC1, 32FC1, rgb8, bgr8, mono8) and CameraInfo."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sensor_msgs.msg import CameraInfo, Image

from msgs_py.errors import MessageFormatError
from msgs_py.stamps import make_header

# encoding -> (base dtype, channels)
ENCODINGS: dict[str, tuple[np.dtype, int]] = {
    "16UC1": (np.dtype("u2"), 1),
    "mono16": (np.dtype("u2"), 1),
    "32FC1": (np.dtype("f4"), 1),
    "rgb8": (np.dtype("u1"), 3),
    "bgr8": (np.dtype("u1"), 3),
    "mono8": (np.dtype("u1"), 1),
}


def image_to_msg(array: np.ndarray, encoding: str, frame_id: str, stamp_ns: int = 0) -> Image:
    """Image message from an (H, W) or (H, W, C) array; the array dtype must match the encoding."""
    if encoding not in ENCODINGS:
        raise ValueError(f"unsupported encoding {encoding!r}; supported: {sorted(ENCODINGS)}")
    base, channels = ENCODINGS[encoding]
    array = np.asarray(array)
    expected_ndim = 2 if channels == 1 else 3
    if array.ndim != expected_ndim or (channels > 1 and array.shape[2] != channels):
        raise ValueError(f"{encoding} needs shape (H, W{'' if channels == 1 else f', {channels}'}), got {array.shape}")
    if array.dtype != base:
        raise ValueError(f"{encoding} needs dtype {base}, got {array.dtype}")
    data = np.ascontiguousarray(array, dtype=base.newbyteorder("<"))
    msg = Image()
    msg.header = make_header(frame_id, stamp_ns)
    msg.height, msg.width = int(array.shape[0]), int(array.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(msg.width * channels * base.itemsize)
    msg.data = data.tobytes()
    return msg


def msg_to_image(msg: Image, expected_encoding: str | None = None) -> np.ndarray:
    """(H, W) or (H, W, C) array (a read-only view where the row step has no padding)."""
    if msg.encoding not in ENCODINGS:
        raise MessageFormatError("encoding", f"unsupported encoding {msg.encoding!r}")
    if expected_encoding is not None and msg.encoding != expected_encoding:
        raise MessageFormatError("encoding", f"expected {expected_encoding!r}, got {msg.encoding!r}")
    base, channels = ENCODINGS[msg.encoding]
    dtype = base.newbyteorder(">" if msg.is_bigendian else "<")
    row_bytes = int(msg.width) * channels * base.itemsize
    if msg.step < row_bytes:
        raise MessageFormatError("step", f"{msg.step} < width*channels*bytes = {row_bytes}")
    if len(msg.data) != msg.step * msg.height:
        raise MessageFormatError("data", f"{len(msg.data)} bytes, step*height says {msg.step * msg.height}")
    buffer = np.frombuffer(msg.data, dtype=np.uint8)
    shape = (int(msg.height), int(msg.width)) + (() if channels == 1 else (channels,))
    strides = (int(msg.step), channels * base.itemsize) + (() if channels == 1 else (base.itemsize,))
    if msg.height == 0 or msg.width == 0:
        return np.zeros(shape, dtype=dtype)
    view = np.ndarray(shape=shape, dtype=dtype, buffer=buffer, strides=strides)
    return view if dtype.isnative else view.astype(base)


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int


def camera_info_from_intrinsics(intrinsics: Intrinsics, frame_id: str, stamp_ns: int = 0) -> CameraInfo:
    """CameraInfo for an undistorted pinhole camera (plumb_bob, zero distortion)."""
    fx, fy, cx, cy = (float(v) for v in (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy))
    msg = CameraInfo()
    msg.header = make_header(frame_id, stamp_ns)
    msg.width, msg.height = int(intrinsics.width), int(intrinsics.height)
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


def intrinsics_from_camera_info(msg: CameraInfo) -> Intrinsics:
    """Pinhole intrinsics back from CameraInfo.k."""
    k = np.asarray(msg.k, dtype=float)
    if k.shape != (9,) or not np.isfinite(k).all() or k[0] <= 0 or k[4] <= 0:
        raise MessageFormatError("k", f"invalid camera matrix {k.tolist()}")
    if msg.width <= 0 or msg.height <= 0:
        raise MessageFormatError("width/height", f"invalid size {msg.width}x{msg.height}")
    return Intrinsics(float(k[0]), float(k[4]), float(k[2]), float(k[5]), int(msg.width), int(msg.height))
