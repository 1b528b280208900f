"""rclpy message -> CDR bytes through the rosbags typestore (exact-size CDR any bag reader accepts).

``rclpy.serialization.serialize_message`` on these Jazzy wheels returns buffers with trailing bytes past
the message (and uninitialised alignment padding): rclpy reads them back, but rosbags' reader (AnyReader)
rejects them ("CDR message size mismatch"). Messages built by msgs_py are therefore copied field by field
into the typestore's classes and serialized by rosbags. DDS payloads (recorder_node) are exact already.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype

from vtdp_ros.graph.bagging import typestore

_DTYPES = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
           "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32, "int64": np.int64,
           "uint64": np.uint64, "float32": np.float32, "float64": np.float64}


def to_rosbags(msg: Any, msgtype: str) -> Any:
    """The typestore (rosbags) message of ``msgtype`` holding ``msg``'s (an rclpy message's) values."""
    store = typestore()
    _, fields = store.fielddefs[msgtype]
    values = {name: _value(getattr(msg, name), desc) for name, desc in fields}
    return store.types[msgtype](**values)


def _value(value: Any, desc: tuple) -> Any:
    kind, detail = desc
    if kind == Nodetype.BASE:
        return value
    if kind == Nodetype.NAME:
        return to_rosbags(value, detail)
    (item_kind, item_detail), _ = detail
    if item_kind == Nodetype.BASE and item_detail[0] in _DTYPES:
        if isinstance(value, (bytes, bytearray, memoryview)):
            return np.frombuffer(value, np.uint8).copy()
        return np.asarray(value, dtype=_DTYPES[item_detail[0]])
    if item_kind == Nodetype.NAME:
        return [to_rosbags(v, item_detail) for v in value]
    return list(value)


def serialize(msg: Any, msgtype: str) -> bytes:
    """CDR (little endian, with encapsulation header) of an rclpy message, via rosbags."""
    return bytes(typestore().serialize_cdr(to_rosbags(msg, msgtype), msgtype))
