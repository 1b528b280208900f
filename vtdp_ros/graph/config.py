"""Loading of config/safety.yaml and config/graphs/*.yaml (typed, validated, errors name the field)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from sim_bridge import resources
from sim_bridge import validation as v

# import root of the packages (the checkout; installed: site-packages); data: sim_bridge.resources
REPO_ROOT = Path(__file__).resolve().parents[2]


class GraphConfigError(v.ConfigError):
    """A graph or safety config file is missing or has an invalid field (named in the message)."""


def config_dir() -> Path:
    """The config directory (sim_bridge.resources: $VTDP_CONFIG_DIR, installed share/, the checkout)."""
    return resources.config_dir()


def resolve_config_path(path: str | Path) -> Path:
    """Absolute path. ``config/...`` and ``models/...`` are taken from the resolved data directories (so
    they work from a checkout and from an install); another relative path from the working directory
    when it exists there, else from the checkout root (the old behaviour)."""
    candidate = Path(path)
    if candidate.is_absolute():
        return candidate
    if candidate.parts and candidate.parts[0] in ("config", "models"):
        return resources.resolve(candidate.parts[0])[0].joinpath(*candidate.parts[1:])
    if candidate.exists():
        return candidate.resolve()
    return REPO_ROOT / candidate


def load_yaml(path: str | Path) -> dict[str, Any]:
    """A YAML mapping from ``path`` (see :func:`resolve_config_path`)."""
    resolved = resolve_config_path(path)
    try:
        return v.load_yaml_file(resolved)
    except v.ConfigError as error:
        raise GraphConfigError(str(error)) from None


def _number(data: dict[str, Any], key: str, where: str, minimum: float = 0.0, exclusive: bool = True) -> float:
    """A finite number > minimum (>= with exclusive=False); NaN and inf never pass (a NaN limit disables it)."""
    try:
        value = v.require_key(data, key, where)
        return v.number(value, v.join(where, key), **({"gt": minimum} if exclusive else {"ge": minimum}))
    except v.ConfigError as error:
        raise GraphConfigError(str(error)) from None


def _section(data: dict[str, Any], key: str, where: str) -> dict[str, Any]:
    # a missing section reports its first missing key (safety.yaml: contact.max_pad_normal_force_n)
    try:
        return v.mapping(data.get(key, {}), v.join(where, key))
    except v.ConfigError as error:
        raise GraphConfigError(str(error)) from None


@dataclass(frozen=True)
class SafetyLimits:
    """Limits of the command path (SI units)."""

    max_linear_speed_m_s: float
    max_angular_speed_rad_s: float
    max_gripper_speed_m_s: float
    stale_command_ms: float
    max_pad_normal_force_n: float
    stale_sensor_ms: float

    def __post_init__(self) -> None:
        # also when built in code: a NaN limit makes every `value > limit` False, i.e. no limit at all
        for name, value in vars(self).items():
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                v.number(value, f"SafetyLimits.{name}", gt=0)


def load_safety(path: str | Path = "config/safety.yaml") -> SafetyLimits:
    """SafetyLimits from config/safety.yaml."""
    data = load_yaml(path)
    name = resolve_config_path(path).name
    if "workspace" in data:
        _workspace_from(data, name)  # safety_node's section: a broken one fails every loader of this file
    command, contact, sensors = (_section(data, k, name) for k in ("command", "contact", "sensors"))
    # zero or negative limits make no sense (a zero speed freezes the arm); NaN/inf would disable the filter
    return SafetyLimits(
        max_linear_speed_m_s=_number(command, "max_linear_speed_m_s", f"{name}: command"),
        max_angular_speed_rad_s=_number(command, "max_angular_speed_rad_s", f"{name}: command"),
        max_gripper_speed_m_s=_number(command, "max_gripper_speed_m_s", f"{name}: command"),
        stale_command_ms=_number(command, "stale_command_ms", f"{name}: command"),
        max_pad_normal_force_n=_number(contact, "max_pad_normal_force_n", f"{name}: contact"),
        stale_sensor_ms=_number(sensors, "stale_sensor_ms", f"{name}: sensors"),
    )


@dataclass(frozen=True)
class WorkspaceBox:
    """The box (base frame, m) the TCP must stay in (safety.yaml: workspace; used by safety_node)."""

    tcp_min_m: tuple[float, float, float]
    tcp_max_m: tuple[float, float, float]


def load_workspace(path: str | Path = "config/safety.yaml") -> WorkspaceBox:
    """WorkspaceBox from the ``workspace`` section of config/safety.yaml (min < max on every axis)."""
    return _workspace_from(load_yaml(path), resolve_config_path(path).name)


def _workspace_from(data: dict[str, Any], name: str) -> WorkspaceBox:
    where = v.join(name, "workspace")
    try:
        section = v.mapping(v.require_key(data, "workspace", name), where)
        v.check_keys(section, ("tcp_min_m", "tcp_max_m"), where)
        low = v.number_list(v.require_key(section, "tcp_min_m", where), v.join(where, "tcp_min_m"), length=3)
        high = v.number_list(v.require_key(section, "tcp_max_m", where), v.join(where, "tcp_max_m"), length=3)
    except v.ConfigError as error:
        raise GraphConfigError(str(error)) from None
    if not all(a < b for a, b in zip(low, high, strict=True)):
        raise GraphConfigError(f"{where}.tcp_max_m: expected > tcp_min_m on every axis, got min {low} max {high}")
    return WorkspaceBox(tuple(low), tuple(high))  # type: ignore[arg-type]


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
    drivers: Any = None  # vtdp_ros.graph.drivers.DriverSwitch (real.yaml: ours or the vendors' drivers)
    drivers_mode: str | None = None  # the mode apply_drivers chose


def load_graph(path: str | Path) -> GraphConfig:
    """GraphConfig from a config/graphs/*.yaml file."""
    data = load_yaml(path)
    where = resolve_config_path(path).name
    try:
        return _build_graph(data, where, Path(path).stem)
    except GraphConfigError:
        raise
    except v.ConfigError as error:
        raise GraphConfigError(str(error)) from None


_GRAPH_KEYS = ("name", "processes", "parameters", "expect_groups", "driver_groups", "ros_env", "timing", "drivers")
_PROCESS_KEYS = ("name", "node", "required", "args")


def _build_graph(data: dict[str, Any], where: str, default_name: str) -> GraphConfig:
    v.check_keys(data, _GRAPH_KEYS, where)
    processes = []
    entries = data.get("processes", [])
    if not isinstance(entries, list):
        raise v.fail(v.join(where, "processes"), "a list of {name, node} mappings", entries)
    for i, entry in enumerate(entries):
        at = v.join(where, f"processes[{i}]")
        if not isinstance(entry, dict) or "name" not in entry or "node" not in entry:
            raise GraphConfigError(f"{at}: needs 'name' and 'node'")
        v.check_keys(entry, _PROCESS_KEYS, at)
        processes.append(
            ProcessConfig(
                name=v.text(entry["name"], f"{at}.name"),
                node=v.text(entry["node"], f"{at}.node"),
                required=v.boolean(entry.get("required", True), f"{at}.required"),
                args=v.string_list(entry.get("args", []), f"{at}.args"),
            )
        )
    parameters = v.mapping(data.get("parameters", {}), v.join(where, "parameters"), allow_none=True)
    for node, params in parameters.items():
        v.mapping(params, v.join(where, f"parameters.{node}"))
    if "twin_merger" in parameters:
        check_twin_merger(parameters["twin_merger"], v.join(where, "parameters.twin_merger"))
    timing = _section(data, "timing", where)
    ros_env = v.mapping(data.get("ros_env") or {}, v.join(where, "ros_env"))
    for key, value in ros_env.items():
        if not isinstance(value, (str, int)) or isinstance(value, bool):
            raise v.fail(v.join(where, f"ros_env.{key}"), "a string", value)
    return GraphConfig(
        name=v.text(data.get("name", default_name), v.join(where, "name")),
        processes=processes,
        parameters=parameters,
        expect_groups=v.string_list(data.get("expect_groups", []), v.join(where, "expect_groups")),
        driver_groups=v.string_list(data.get("driver_groups", []), v.join(where, "driver_groups")),
        ros_env={str(k): str(val) for k, val in ros_env.items()},
        startup_timeout_s=_number(timing, "startup_timeout_s", f"{where}: timing"),
        shutdown_grace_s=_number(timing, "shutdown_grace_s", f"{where}: timing", exclusive=False),
        death_report_grace_s=_number(timing, "death_report_grace_s", f"{where}: timing", exclusive=False),
        drivers=_drivers(data, where),
    )


def _drivers(data: dict[str, Any], where: str) -> Any:
    if "drivers" not in data:
        return None
    from vtdp_ros.graph.drivers import parse_drivers

    return parse_drivers(data["drivers"], v.join(where, "drivers"))


def check_twin_merger(params: dict[str, Any], where: str) -> None:
    """The merge settings of the twin_merger node, where given: point counts > 0 (-5 visual points would
    record empty clouds), crop box min < max per axis, gripper radius > 0, voxel size >= 0."""
    for key in ("n_visual", "n_tactile", "prefilter_max_points"):
        if key in params:
            v.integer(params[key], f"{where}.{key}", gt=0)
    if "gripper_radius_m" in params:
        v.number(params["gripper_radius_m"], f"{where}.gripper_radius_m", gt=0)
    if "voxel_m" in params:
        v.number(params["voxel_m"], f"{where}.voxel_m", ge=0)
    if "crop_box_min_m" in params or "crop_box_max_m" in params:
        low = v.number_list(v.require_key(params, "crop_box_min_m", where), f"{where}.crop_box_min_m", length=3)
        high = v.number_list(v.require_key(params, "crop_box_max_m", where), f"{where}.crop_box_max_m", length=3)
        if not all(a < b for a, b in zip(low, high, strict=True)):
            raise GraphConfigError(f"{where}.crop_box_max_m: expected > crop_box_min_m on every axis, got "
                                   f"min {low} max {high}")


def ros_params_yaml(parameters: dict[str, dict[str, Any]]) -> str:
    """A ROS 2 --params-file document ({node: {ros__parameters: {...}}})."""
    return yaml.safe_dump({node: {"ros__parameters": params} for node, params in parameters.items()})
