"""Our semantic messages: typed dataclasses carried as JSON in std_msgs/String.

Every message has a ``kind`` (the class) and a ``version``; :func:`decode` validates both and every
field's type, and raises :class:`~msgs_py.errors.MessageFormatError` naming the bad field.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, TypeVar

from std_msgs.msg import String

from msgs_py.errors import MessageFormatError

SCHEMA_VERSION = 1


@dataclass
class TaskRequest:
    """Ask the cell for a task episode (reset to ``task`` with ``seed``)."""

    KIND: ClassVar[str] = "task_request"
    task: str
    seed: int = 0
    instruction: str = ""
    request_id: str = ""
    version: int = SCHEMA_VERSION


EPISODE_EVENT_KINDS = ("start", "end", "abort", "recorder_opened", "recorder_closed", "reset_done")


@dataclass
class EpisodeEvent:
    """Episode life cycle: start/end/abort from the episode driver; recorder and sim acknowledgements."""

    KIND: ClassVar[str] = "episode_event"
    event: Literal["start", "end", "abort", "recorder_opened", "recorder_closed", "reset_done"]
    episode_id: str
    task: str = ""
    seed: int = 0
    success: bool = False
    info: dict[str, Any] = field(default_factory=dict)
    version: int = SCHEMA_VERSION


@dataclass
class SkillStep:
    """One atomic skill with its parameters."""

    skill: str
    params: dict[str, Any] = field(default_factory=dict)
    description: str = ""


@dataclass
class SkillPlan:
    """A VLM-planned sequence of atomic skills."""

    KIND: ClassVar[str] = "skill_plan"
    plan_id: str
    instruction: str
    steps: list[SkillStep]
    task: str = ""
    version: int = SCHEMA_VERSION


@dataclass
class SkillStatus:
    """Execution state of one step of a plan."""

    KIND: ClassVar[str] = "skill_status"
    plan_id: str
    step_index: int
    skill: str
    state: Literal["pending", "running", "succeeded", "failed", "aborted"]
    message: str = ""
    version: int = SCHEMA_VERSION


MESSAGE_TYPES: dict[str, type] = {cls.KIND: cls for cls in (TaskRequest, EpisodeEvent, SkillPlan, SkillStatus)}
T = TypeVar("T")


def to_dict(message: Any) -> dict[str, Any]:
    """Plain dict with ``kind`` added."""
    data = dataclasses.asdict(message)
    data["kind"] = type(message).KIND
    return data


def encode(message: Any) -> String:
    """std_msgs/String holding the JSON of a semantic message."""
    if type(message).__name__ not in {cls.__name__ for cls in MESSAGE_TYPES.values()}:
        raise TypeError(f"not a semantic message: {type(message).__name__}")
    return String(data=json.dumps(to_dict(message), sort_keys=True))


def _check(value: Any, annotation: Any, path: str) -> Any:
    origin = typing.get_origin(annotation)
    if annotation is Any:
        return value
    if origin is Literal:
        if value not in typing.get_args(annotation):
            raise MessageFormatError(path, f"{value!r} not one of {list(typing.get_args(annotation))}")
        return value
    if origin is list:
        if not isinstance(value, list):
            raise MessageFormatError(path, f"expected a list, got {type(value).__name__}")
        (item,) = typing.get_args(annotation)
        return [_check(v, item, f"{path}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
            raise MessageFormatError(path, "expected an object with string keys")
        return value
    if origin in (typing.Union, types.UnionType):
        for option in typing.get_args(annotation):
            try:
                return _check(value, option, path)
            except MessageFormatError:
                continue
        raise MessageFormatError(path, f"{value!r} matches none of {annotation}")
    if dataclasses.is_dataclass(annotation):
        return _from_dict(annotation, value, path)
    if annotation is type(None):
        if value is not None:
            raise MessageFormatError(path, "expected null")
        return value
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise MessageFormatError(path, f"expected a number, got {type(value).__name__}")
        return float(value)
    if annotation in (int, str, bool):
        if not isinstance(value, annotation) or (annotation is int and isinstance(value, bool)):
            raise MessageFormatError(path, f"expected {annotation.__name__}, got {type(value).__name__}")
        return value
    raise TypeError(f"unsupported annotation {annotation!r} at {path}")


def _from_dict(cls: type[T], data: Any, path: str) -> T:
    if not isinstance(data, dict):
        raise MessageFormatError(path or "<root>", f"expected an object, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    prefix = f"{path}." if path else ""
    kwargs = {}
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names - {"kind"}
    if unknown:
        raise MessageFormatError(f"{prefix}{sorted(unknown)[0]}", "unknown field")
    for f in dataclasses.fields(cls):
        where = f"{prefix}{f.name}"
        if f.name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise MessageFormatError(where, "missing required field")
            continue
        kwargs[f.name] = _check(data[f.name], hints[f.name], where)
    return cls(**kwargs)


def _reject_constant(name: str) -> Any:
    raise MessageFormatError("data", f"{name} is not valid JSON (numbers must be finite)")


def decode(msg: String | str, expected: type[T] | None = None) -> T:
    """Parse and validate a semantic message; ``expected`` pins the class."""
    text = msg.data if isinstance(msg, String) else msg
    if not isinstance(text, str):
        raise MessageFormatError("data", f"expected a JSON string, got {type(text).__name__}")
    try:
        # NaN / Infinity are not JSON (RFC 8259); Python's parser would let them through into plan parameters
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as error:
        raise MessageFormatError("data", f"not JSON: {error}") from None
    except RecursionError:
        raise MessageFormatError("data", "JSON nested too deeply") from None
    if not isinstance(data, dict):
        raise MessageFormatError("data", "JSON is not an object")
    kind = data.get("kind")
    if not isinstance(kind, str) or kind not in MESSAGE_TYPES:
        raise MessageFormatError("kind", f"unknown kind {kind!r}")
    cls = MESSAGE_TYPES[kind]
    if expected is not None and cls is not expected:
        raise MessageFormatError("kind", f"expected {expected.KIND!r}, got {kind!r}")
    version = data.get("version")
    if version != SCHEMA_VERSION:
        raise MessageFormatError("version", f"unsupported version {version!r} (this build reads {SCHEMA_VERSION})")
    return _from_dict(cls, data, "")
