"""config/real_cell.yaml: the hardware adapters' settings, typed and validated (no rclpy imports).

Each node reads its own section; every error is a :class:`sim_bridge.validation.ConfigError` whose message
names the file and key (``real_cell.yaml: gripper.port: expected an integer >= 1 <= 65535, got 70000``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sim_bridge import validation as v
from vtdp_ros.graph.config import resolve_config_path

DEFAULT_PATH = "config/real_cell.yaml"


def _section(path: str | Path, key: str, allowed: tuple[str, ...]) -> tuple[dict[str, Any], str]:
    resolved = resolve_config_path(path)
    data = v.load_yaml_file(resolved)
    where = v.join(resolved.name, key)
    section = v.mapping(v.require_key(data, key, resolved.name), where)
    v.check_keys(section, allowed, where)
    for name in allowed:
        v.require_key(section, name, where)
    return section, where


def _host(value: Any, where: str) -> str:
    text = v.text(value, where)
    if any(c.isspace() for c in text):
        raise v.fail(where, "a host name or IP address without spaces", value)
    return text


def positive_parameter(name: str, value: Any) -> float:
    """A ROS parameter that must be a finite number > 0 (periods, rates): ValueError naming it otherwise."""
    return v.number(value, f"parameter {name}", gt=0)


@dataclass(frozen=True)
class UrRtdeConfig:
    robot_ip: str
    tcp_offset: tuple[float, ...]  # x, y, z (m), rx, ry, rz (rad, axis-angle) of the TCP in tool0
    control_hz: float
    speedl_acceleration_m_s2: float
    state_publish_hz: float
    watchdog_min_hz: float | None
    diagnostics_period_s: float

    @property
    def tcp_offset_z_m(self) -> float:
        return float(self.tcp_offset[2])


def load_ur_rtde(path: str | Path = DEFAULT_PATH) -> UrRtdeConfig:
    keys = ("robot_ip", "tcp_offset", "control_hz", "speedl_acceleration_m_s2", "state_publish_hz",
            "watchdog_min_hz", "diagnostics_period_s")
    s, w = _section(path, "ur_rtde", keys)
    offset = v.number_list(s["tcp_offset"], v.join(w, "tcp_offset"), length=6)
    if any(abs(x) > 1e-9 for x in (offset[0], offset[1], *offset[3:])):
        # the command path (twist_to_action, bound_to_workspace) assumes a TCP straight along tool0 z
        raise v.ConfigError(f"{v.join(w, 'tcp_offset')}: only a z offset is supported ([0, 0, z, 0, 0, 0]), "
                            f"got {offset}")
    return UrRtdeConfig(
        robot_ip=_host(s["robot_ip"], v.join(w, "robot_ip")),
        tcp_offset=tuple(offset),
        control_hz=v.number(s["control_hz"], v.join(w, "control_hz"), gt=0, le=500),
        speedl_acceleration_m_s2=v.number(s["speedl_acceleration_m_s2"], v.join(w, "speedl_acceleration_m_s2"),
                                          gt=0, le=5),
        state_publish_hz=v.number(s["state_publish_hz"], v.join(w, "state_publish_hz"), gt=0, le=500),
        watchdog_min_hz=v.number(s["watchdog_min_hz"], v.join(w, "watchdog_min_hz"), gt=0, allow_none=True),
        diagnostics_period_s=v.number(s["diagnostics_period_s"], v.join(w, "diagnostics_period_s"), gt=0),
    )


@dataclass(frozen=True)
class StreamProfile:
    width: int
    height: int
    fps: int


@dataclass(frozen=True)
class RealsenseConfig:
    serial: str  # "" = the first device
    depth: StreamProfile
    color: StreamProfile
    publish_points: bool
    max_depth_m: float
    frame_timeout_s: float


def _profile(value: Any, where: str) -> StreamProfile:
    data = v.mapping(value, where)
    v.check_keys(data, ("width", "height", "fps"), where)
    return StreamProfile(*(v.integer(v.require_key(data, k, where), v.join(where, k), gt=0)
                           for k in ("width", "height", "fps")))


def load_realsense(path: str | Path = DEFAULT_PATH) -> RealsenseConfig:
    keys = ("serial", "depth", "color", "publish_points", "max_depth_m", "frame_timeout_s")
    s, w = _section(path, "realsense", keys)
    serial = s["serial"]
    if not isinstance(serial, str) or any(c.isspace() for c in serial):
        raise v.fail(v.join(w, "serial"), 'a serial number string ("" = the first device)', serial)
    return RealsenseConfig(
        serial=serial,
        depth=_profile(s["depth"], v.join(w, "depth")),
        color=_profile(s["color"], v.join(w, "color")),
        publish_points=v.boolean(s["publish_points"], v.join(w, "publish_points")),
        max_depth_m=v.number(s["max_depth_m"], v.join(w, "max_depth_m"), gt=0),
        frame_timeout_s=v.number(s["frame_timeout_s"], v.join(w, "frame_timeout_s"), gt=0),
    )


@dataclass(frozen=True)
class GripperConfig:
    host: str
    port: int
    width_max_m: float
    position_open: int
    position_closed: int
    force_min_n: float
    force_max_n: float
    default_force_n: float
    speed_min_m_s: float
    speed_max_m_s: float
    speed_m_s: float
    poll_hz: float
    timeout_s: float
    activate_timeout_s: float


def load_gripper(path: str | Path = DEFAULT_PATH) -> GripperConfig:
    keys = ("host", "port", "width_max_m", "position_open", "position_closed", "force_min_n", "force_max_n",
            "default_force_n", "speed_min_m_s", "speed_max_m_s", "speed_m_s", "poll_hz", "timeout_s",
            "activate_timeout_s")
    s, w = _section(path, "gripper", keys)
    at = {k: v.join(w, k) for k in keys}
    cfg = GripperConfig(
        host=_host(s["host"], at["host"]),
        port=v.integer(s["port"], at["port"], ge=1, le=65535),
        width_max_m=v.number(s["width_max_m"], at["width_max_m"], gt=0, le=0.5),
        position_open=v.integer(s["position_open"], at["position_open"], ge=0, le=255),
        position_closed=v.integer(s["position_closed"], at["position_closed"], ge=0, le=255),
        force_min_n=v.number(s["force_min_n"], at["force_min_n"], ge=0),
        force_max_n=v.number(s["force_max_n"], at["force_max_n"], gt=0),
        default_force_n=v.number(s["default_force_n"], at["default_force_n"], gt=0),
        speed_min_m_s=v.number(s["speed_min_m_s"], at["speed_min_m_s"], ge=0),
        speed_max_m_s=v.number(s["speed_max_m_s"], at["speed_max_m_s"], gt=0),
        speed_m_s=v.number(s["speed_m_s"], at["speed_m_s"], gt=0),
        poll_hz=v.number(s["poll_hz"], at["poll_hz"], gt=0, le=200),
        timeout_s=v.number(s["timeout_s"], at["timeout_s"], gt=0),
        activate_timeout_s=v.number(s["activate_timeout_s"], at["activate_timeout_s"], gt=0),
    )
    if cfg.position_open == cfg.position_closed:
        raise v.ConfigError(f"{at['position_closed']}: expected a value other than position_open "
                            f"({cfg.position_open}), got {cfg.position_closed}")
    if not cfg.force_min_n < cfg.force_max_n:
        raise v.ConfigError(f"{at['force_max_n']}: expected > force_min_n ({cfg.force_min_n:g}), "
                            f"got {cfg.force_max_n:g}")
    if not cfg.speed_min_m_s < cfg.speed_max_m_s:
        raise v.ConfigError(f"{at['speed_max_m_s']}: expected > speed_min_m_s ({cfg.speed_min_m_s:g}), "
                            f"got {cfg.speed_max_m_s:g}")
    return cfg


@dataclass(frozen=True)
class TeleopConfig:
    device: str
    frame: str
    rate_hz: float
    linear_speed_m_s: float
    angular_speed_rad_s: float
    key_hold_s: float
    gripper_step_m: float
    gripper_force_n: float
    deadband: float


def load_teleop(path: str | Path = DEFAULT_PATH) -> TeleopConfig:
    keys = ("device", "frame", "rate_hz", "linear_speed_m_s", "angular_speed_rad_s", "key_hold_s", "gripper_step_m",
            "gripper_force_n", "deadband")
    s, w = _section(path, "teleop", keys)
    at = {k: v.join(w, k) for k in keys}
    return TeleopConfig(
        device=v.text(s["device"], at["device"], choices=("keyboard", "spacemouse")),
        frame=v.text(s["frame"], at["frame"], choices=("base", "tool0")),
        rate_hz=v.number(s["rate_hz"], at["rate_hz"], gt=0, le=200),
        linear_speed_m_s=v.number(s["linear_speed_m_s"], at["linear_speed_m_s"], gt=0),
        angular_speed_rad_s=v.number(s["angular_speed_rad_s"], at["angular_speed_rad_s"], gt=0),
        key_hold_s=v.number(s["key_hold_s"], at["key_hold_s"], gt=0),
        gripper_step_m=v.number(s["gripper_step_m"], at["gripper_step_m"], gt=0),
        gripper_force_n=v.number(s["gripper_force_n"], at["gripper_force_n"], gt=0),
        deadband=v.number(s["deadband"], at["deadband"], ge=0, lt=1),
    )
