"""Header and stamp helpers (integer nanoseconds everywhere)."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from std_msgs.msg import Header

from msgs_py.errors import MessageFormatError


def ns_to_time(stamp_ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds."""
    if stamp_ns < 0:
        raise ValueError(f"stamp must be >= 0 ns, got {stamp_ns}")
    return Time(sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000))


def time_to_ns(stamp: Time) -> int:
    """Integer nanoseconds from builtin_interfaces/Time."""
    if not 0 <= stamp.nanosec < 1_000_000_000:
        raise MessageFormatError("header.stamp.nanosec", f"{stamp.nanosec} out of range")
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def seconds_to_ns(t_s: float) -> int:
    """Seconds (float) to integer nanoseconds, rounded."""
    return int(round(t_s * 1e9))


def make_header(frame_id: str, stamp_ns: int = 0) -> Header:
    """std_msgs/Header with frame id and stamp."""
    return Header(frame_id=frame_id, stamp=ns_to_time(stamp_ns))


def require_frame(header: Header, expected_frame: str | None) -> None:
    """Raise when ``expected_frame`` is given and the header names another frame."""
    if expected_frame is not None and header.frame_id != expected_frame:
        raise MessageFormatError("header.frame_id", f"expected '{expected_frame}', got '{header.frame_id}'")


def header_from_cdr(data: bytes | memoryview) -> tuple[int, str]:
    """(stamp_ns, frame_id) of a serialized (CDR) message whose first field is a std_msgs/Header.

    Reads 4-byte encapsulation, int32 sec, uint32 nanosec, then the frame_id string, without
    deserializing the rest (cheap for multi-megabyte clouds).
    """
    view = memoryview(data)
    if len(view) < 16:
        raise MessageFormatError("header", f"{len(view)} bytes is too short for a CDR header")
    kind = bytes(view[0:2])
    if kind not in (b"\x00\x00", b"\x00\x01"):
        raise MessageFormatError("header", f"unknown CDR encapsulation {kind.hex()}")
    order = "<" if kind == b"\x00\x01" else ">"
    import struct

    sec, nanosec, length = struct.unpack_from(f"{order}iII", view, 4)
    if length == 0 or 16 + length > len(view):
        raise MessageFormatError("header.frame_id", f"string length {length} out of range")
    frame_id = bytes(view[16 : 16 + length - 1]).decode("utf-8")
    return int(sec) * 1_000_000_000 + int(nanosec), frame_id
