"""One validation layer for every config file and command-line input of the project.

ROS-free (sim_bridge and vtdp_ros both import it). Every error is a :class:`ConfigError` (a ValueError)
whose message starts with the file and the key path, then says what was expected and what was found, e.g.
``safety.yaml: command.max_linear_speed_m_s: expected a finite number > 0, got nan``.

Rules shared by all loaders:

- YAML syntax errors name the file and the line (``datagen.yaml:7: not valid YAML: ...``);
- no float anywhere in a config file may be NaN or infinite (checked once for the whole document at
  load time); null is the way to switch something off, where a key allows it;
- a boolean key takes only YAML booleans (``true``/``false``); the string ``"false"`` is an error;
- numbers are never booleans, and integers are never floats with a fractional part.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml


class VtdpError(Exception):
    """Base of the project's expected failures: the CLI reports them as one line and exit code 2."""


class ConfigError(VtdpError, ValueError):
    """A configuration file is missing, malformed, or has an invalid field (named in the message)."""


class UsageError(VtdpError, ValueError):
    """A command-line argument or output path is invalid (the message names the option)."""


_MISSING = object()


# ---- files ---------------------------------------------------------------------------------------------
def load_yaml_file(path: str | Path, name: str | None = None) -> dict[str, Any]:
    """The YAML mapping in ``path``; every failure is a ConfigError naming the file (and the line).

    ``name`` is how the file is named in messages (default: the file name).
    """
    path = Path(path)
    label = name or path.name
    if not path.exists():
        raise ConfigError(f"{label}: config file not found: {path}")
    if not path.is_file():
        raise ConfigError(f"{label}: not a file: {path}")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise ConfigError(f"{label}: not UTF-8 text ({error.reason} at byte {error.start})") from None
    except OSError as error:
        raise ConfigError(f"{label}: cannot read {path}: {error.strerror or error}") from None
    return parse_yaml_text(text, label)


def parse_yaml_text(text: str, label: str) -> dict[str, Any]:
    """Parse a YAML document that must be a mapping with finite numbers; errors start with ``label``."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None) or getattr(error, "context_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        problem = getattr(error, "problem", None) or str(error).splitlines()[0]
        raise ConfigError(f"{label}{line}: not valid YAML: {problem}") from None
    except (ValueError, OverflowError) as error:  # e.g. a huge timestamp PyYAML cannot represent
        raise ConfigError(f"{label}: not valid YAML: {error}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{label}: top level must be a mapping, got {_kind(data)}")
    check_finite_tree(data, label)
    return data


def check_finite_tree(data: Any, where: str) -> None:
    """Reject NaN / infinite floats and non-string keys anywhere in a parsed document."""
    if isinstance(data, float) and not math.isfinite(data):
        raise ConfigError(f"{where}: expected a finite number, got {data!r} (use null to switch a value off "
                          "where that is allowed)")
    if isinstance(data, Mapping):
        for key, value in data.items():
            if not isinstance(key, str):
                raise ConfigError(f"{where}: key {key!r} must be a string")
            check_finite_tree(value, join(where, key))
    elif isinstance(data, (list, tuple)):
        for index, value in enumerate(data):
            check_finite_tree(value, f"{where}[{index}]")


def join(where: str, key: str) -> str:
    """Key path: ``file.yaml`` + ``a`` -> ``file.yaml: a``; ``file.yaml: a`` + ``b`` -> ``file.yaml: a.b``."""
    if ": " in where or not where.endswith((".yaml", ".yml")):
        return f"{where}.{key}"
    return f"{where}: {key}"


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"boolean {value!r}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, Mapping):
        return "a mapping"
    return repr(value)


# ---- values ------------------------------------------------------------------------------------------
def fail(where: str, expected: str, value: Any = _MISSING) -> ConfigError:
    """The error for ``where``: expected ..., got ... (raise it)."""
    got = "" if value is _MISSING else f", got {_kind(value)}"
    return ConfigError(f"{where}: expected {expected}{got}")


def require_key(data: Mapping[str, Any], key: str, where: str) -> Any:
    if not isinstance(data, Mapping):
        raise fail(where, "a mapping", data)
    if key not in data:
        raise ConfigError(f"{join(where, key)}: missing key (required)")
    return data[key]


def mapping(value: Any, where: str, *, allow_none: bool = False) -> dict[str, Any]:
    if value is None and allow_none:
        return {}
    if not isinstance(value, Mapping):
        raise fail(where, "a mapping", value)
    return dict(value)


def check_keys(data: Mapping[str, Any], allowed: Iterable[str], where: str) -> None:
    """Reject keys outside ``allowed`` (a misspelt key is otherwise silently ignored)."""
    allowed = set(allowed)
    unknown = sorted(str(k) for k in set(data) - allowed)
    if unknown:
        raise ConfigError(f"{join(where, unknown[0])}: unknown key (expected one of {sorted(allowed)})")


def number(value: Any, where: str, *, gt: float | None = None, ge: float | None = None,
           lt: float | None = None, le: float | None = None, integer: bool = False,
           allow_none: bool = False) -> Any:
    """A finite number (int when ``integer``) within the given bounds; None only when ``allow_none``."""
    bounds = [f"> {gt:g}" if gt is not None else "", f">= {ge:g}" if ge is not None else "",
              f"< {lt:g}" if lt is not None else "", f"<= {le:g}" if le is not None else ""]
    expected = ("an integer" if integer else "a finite number") + "".join(f" {b}" for b in bounds if b)
    if allow_none:
        expected += " or null"
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise fail(where, expected, value)
    if integer and not isinstance(value, int):
        raise fail(where, expected, value)
    if not integer:
        try:
            value = float(value)  # an int beyond the float range (10**400) cannot be a float setting
        except OverflowError:
            raise fail(where, expected, value) from None
        if not math.isfinite(value):
            raise fail(where, expected, value)
    if ((gt is not None and not value > gt) or (ge is not None and not value >= ge)
            or (lt is not None and not value < lt) or (le is not None and not value <= le)):
        raise fail(where, expected, value)
    return int(value) if integer else float(value)


def integer(value: Any, where: str, **bounds: Any) -> int:
    return number(value, where, integer=True, **bounds)


def boolean(value: Any, where: str) -> bool:
    """Only a YAML boolean (true/false); strings like "false" and numbers are errors."""
    if not isinstance(value, bool):
        raise fail(where, "true or false (a YAML boolean, unquoted)", value)
    return value


def text(value: Any, where: str, *, choices: Iterable[str] | None = None) -> str:
    if not isinstance(value, str) or not value.strip():
        raise fail(where, "a non-empty string", value)
    if choices is not None:
        options = list(choices)
        if value not in options:
            raise fail(where, f"one of {options}", value)
    return value


def number_list(value: Any, where: str, *, length: int | None = None, min_length: int = 0,
                **bounds: Any) -> list[Any]:
    """A list of numbers (each checked as :func:`number` with ``bounds``)."""
    shape = f"a list of {length} numbers" if length is not None else "a list of numbers"
    if not isinstance(value, (list, tuple)):
        raise fail(where, shape, value)
    if (length is not None and len(value) != length) or len(value) < min_length:
        raise ConfigError(f"{where}: expected {shape}, got {len(value)} entries")
    return [number(v, f"{where}[{i}]", **bounds) for i, v in enumerate(value)]


def string_list(value: Any, where: str, *, allow_empty: bool = True) -> list[str]:
    if not isinstance(value, (list, tuple)):
        raise fail(where, "a list of strings", value)
    if not allow_empty and not value:
        raise ConfigError(f"{where}: expected a non-empty list of strings, got an empty list")
    return [text(v, f"{where}[{i}]") for i, v in enumerate(value)]


def check_value(hint: Any, value: Any, where: str) -> Any:
    """Check ``value`` against a (resolved) type hint: float, int, bool, str, list[...], dict, X | None.

    Floats must be finite numbers (never booleans), ints integers, bools YAML booleans. Other hints
    (dataclasses, Any) are returned unchanged for the caller to build.
    """
    import types
    import typing

    origin = typing.get_origin(hint)
    if hint is float:
        return number(value, where)
    if hint is int:
        return integer(value, where)
    if hint is bool:
        return boolean(value, where)
    if hint is str:
        return text(value, where)
    if hint is dict or origin is dict:
        return mapping(value, where)
    if hint is list or origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise fail(where, "a list", value)
        args = typing.get_args(hint)
        item = args[0] if args else Any
        return [check_value(item, v, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(hint)
        if value is None and type(None) in options:
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return check_value(option, value, where)
            except ConfigError as error:
                errors.append(str(error))
        raise ConfigError(errors[0] + (" or null" if type(None) in options else ""))
    return value
