"""Loading of config/safety.yaml and config/graphs/*.yaml (typed, validated, errors name the field)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

REPO_ROOT = Path(__file__).resolve().parents[2]


class GraphConfigError(ValueError):
    """A graph or safety config file is missing or has an invalid field (named in the message)."""


def config_dir() -> Path:
    """config/ of the checkout, or $VTDP_CONFIG_DIR."""
    return Path(os.environ.get("VTDP_CONFIG_DIR", REPO_ROOT / "config"))


def resolve_config_path(path: str | Path) -> Path:
    """Absolute path; relative paths are taken from the config dir's parent (the repo root)."""
    candidate = Path(path)
    if candidate.is_absolute():
        return candidate
    if candidate.parts and candidate.parts[0] == "config":
        return config_dir().joinpath(*candidate.parts[1:])
    return REPO_ROOT / candidate


def load_yaml(path: str | Path) -> dict[str, Any]:
    """A YAML mapping from ``path`` (see :func:`resolve_config_path`)."""
    resolved = resolve_config_path(path)
    if not resolved.is_file():
        raise GraphConfigError(f"config file not found: {resolved}")
    data = yaml.safe_load(resolved.read_text())
    if not isinstance(data, dict):
        raise GraphConfigError(f"{resolved}: top level must be a mapping")
    return data


def _number(data: dict[str, Any], key: str, where: str, minimum: float = 0.0) -> float:
    if key not in data:
        raise GraphConfigError(f"{where}.{key}: missing")
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value < minimum:
        raise GraphConfigError(f"{where}.{key}: expected a number >= {minimum}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class SafetyLimits:
    """Limits of the command path (SI units)."""

    max_linear_speed_m_s: float
    max_angular_speed_rad_s: float
    max_gripper_speed_m_s: float
    stale_command_ms: float
    max_pad_normal_force_n: float
    stale_sensor_ms: float


def load_safety(path: str | Path = "config/safety.yaml") -> SafetyLimits:
    """SafetyLimits from config/safety.yaml."""
    data = load_yaml(path)
    command, contact, sensors = (data.get(k, {}) for k in ("command", "contact", "sensors"))
    return SafetyLimits(
        max_linear_speed_m_s=_number(command, "max_linear_speed_m_s", "command"),
        max_angular_speed_rad_s=_number(command, "max_angular_speed_rad_s", "command"),
        max_gripper_speed_m_s=_number(command, "max_gripper_speed_m_s", "command"),
        stale_command_ms=_number(command, "stale_command_ms", "command"),
        max_pad_normal_force_n=_number(contact, "max_pad_normal_force_n", "contact"),
        stale_sensor_ms=_number(sensors, "stale_sensor_ms", "sensors"),
    )


@dataclass(frozen=True)
class ProcessConfig:
    """One process of a graph: a node console module run with parameters."""

    name: str
    node: str
    required: bool = True
    args: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class GraphConfig:
    """A node graph: processes, their parameters, the topic groups that must come alive."""

    name: str
    processes: list[ProcessConfig]
    parameters: dict[str, dict[str, Any]]
    expect_groups: list[str]
    driver_groups: list[str]
    ros_env: dict[str, str]
    startup_timeout_s: float
    shutdown_grace_s: float
    death_report_grace_s: float


def load_graph(path: str | Path) -> GraphConfig:
    """GraphConfig from a config/graphs/*.yaml file."""
    data = load_yaml(path)
    where = str(path)
    processes = []
    for i, entry in enumerate(data.get("processes", [])):
        if not isinstance(entry, dict) or "name" not in entry or "node" not in entry:
            raise GraphConfigError(f"{where}: processes[{i}] needs 'name' and 'node'")
        processes.append(
            ProcessConfig(
                name=str(entry["name"]),
                node=str(entry["node"]),
                required=bool(entry.get("required", True)),
                args=[str(a) for a in entry.get("args", [])],
            )
        )
    parameters = data.get("parameters", {})
    if not isinstance(parameters, dict) or not all(isinstance(v, dict) for v in parameters.values()):
        raise GraphConfigError(f"{where}: parameters must map node names to mappings")
    timing = data.get("timing", {})
    return GraphConfig(
        name=str(data.get("name", Path(path).stem)),
        processes=processes,
        parameters=parameters,
        expect_groups=[str(g) for g in data.get("expect_groups", [])],
        driver_groups=[str(g) for g in data.get("driver_groups", [])],
        ros_env={str(k): str(v) for k, v in (data.get("ros_env") or {}).items()},
        startup_timeout_s=_number(timing, "startup_timeout_s", "timing"),
        shutdown_grace_s=_number(timing, "shutdown_grace_s", "timing"),
        death_report_grace_s=_number(timing, "death_report_grace_s", "timing"),
    )


def ros_params_yaml(parameters: dict[str, dict[str, Any]]) -> str:
    """A ROS 2 --params-file document ({node: {ros__parameters: {...}}})."""
    return yaml.safe_dump({node: {"ros__parameters": params} for node, params in parameters.items()})
