"""Typed, validated configuration of the simulated cell, loaded from config/*.yaml."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import yaml

REPO_ROOT = Path(__file__).resolve().parent.parent


def config_dir() -> Path:
    """config/ of the checkout, or $VTDP_CONFIG_DIR when set (e.g. an installed share/ folder)."""
    return Path(os.environ.get("VTDP_CONFIG_DIR", REPO_ROOT / "config"))


class ConfigError(ValueError):
    """A configuration file is missing, malformed, or has an invalid field (named in the message)."""


def load_yaml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise ConfigError(f"{path}: not valid YAML: {error}") from error
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping")
    return data


def build_dataclass(cls: type, data: Any, where: str) -> Any:
    """Construct dataclass ``cls`` from a mapping, naming the offending field on any mismatch."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(fields)
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {sorted(unknown)}")
    kwargs = {}
    for name, field in fields.items():
        if name not in data:
            if field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{where}.{name}: missing required field")
            continue
        value = data[name]
        nested = _nested_dataclass(field.type)
        if nested is not None:
            value = build_dataclass(nested, value, f"{where}.{name}")
        kwargs[name] = value
    try:
        instance = cls(**kwargs)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{where}: {error}") from error
    validate = getattr(instance, "validate", None)
    if validate is not None:
        validate(where)
    return instance


def _nested_dataclass(type_hint: Any) -> type | None:
    if isinstance(type_hint, str):
        return _DATACLASS_REGISTRY.get(type_hint)
    return type_hint if dataclasses.is_dataclass(type_hint) else None


def _require(condition: bool, where: str, message: str) -> None:
    if not condition:
        raise ConfigError(f"{where}: {message}")


def _check_len(value: Any, n: int, where: str) -> None:
    _require(isinstance(value, (list, tuple)) and len(value) == n, where, f"expected a list of {n} numbers")
    _require(all(isinstance(v, (int, float)) for v in value), where, "entries must be numbers")


@dataclasses.dataclass
class UR5Config:
    dh_d_m: list[float]
    dh_a_m: list[float]
    dh_alpha_rad: list[float]
    joint_names: list[str]
    joint_lower_rad: list[float]
    joint_upper_rad: list[float]
    joint_velocity_limit_rad_s: float
    joint_max_torque_nm: list[float]
    home_joint_positions_rad: list[float]

    def validate(self, where: str) -> None:
        for name in ("dh_d_m", "dh_a_m", "dh_alpha_rad", "joint_lower_rad", "joint_upper_rad",
                     "joint_max_torque_nm", "home_joint_positions_rad"):
            _check_len(getattr(self, name), 6, f"{where}.{name}")
        _require(len(self.joint_names) == 6, f"{where}.joint_names", "expected 6 joint names")
        _require(self.joint_velocity_limit_rad_s > 0, f"{where}.joint_velocity_limit_rad_s", "must be > 0")


@dataclasses.dataclass
class GripperConfig:
    tcp_offset_from_tool0_m: float
    width_min_m: float
    width_max_m: float
    max_grip_force_n: float
    finger_stiffness_n_m: float
    finger_damping_n_s_m: float
    finger_speed_m_s: float
    finger_mass_kg: float

    def validate(self, where: str) -> None:
        _require(0 <= self.width_min_m < self.width_max_m, f"{where}.width_max_m", "needs 0 <= min < max")
        _require(self.max_grip_force_n > 0, f"{where}.max_grip_force_n", "must be > 0")


@dataclasses.dataclass
class ControlConfig:
    physics_hz: int
    control_hz: int
    max_translation_m: float
    max_rotation_rad: float
    max_gripper_delta_m: float
    ik_iterations: int
    ik_damping: float
    reanchor_error_m: float

    def validate(self, where: str) -> None:
        _require(self.physics_hz > 0 and self.control_hz > 0, f"{where}.control_hz", "rates must be > 0")
        _require(self.physics_hz % self.control_hz == 0, f"{where}.control_hz",
                 "physics_hz must be a multiple of control_hz")


@dataclasses.dataclass
class RobotConfig:
    ur5: UR5Config
    gripper: GripperConfig
    control: ControlConfig


@dataclasses.dataclass
class GelSightConfig:
    sensing_area_m: list[float]
    taxel_grid: list[int]
    gel_thickness_m: float
    contact_stiffness_n_m: float
    contact_damping_n_s_m: float
    friction: float
    pad_names: list[str]

    def validate(self, where: str) -> None:
        _check_len(self.sensing_area_m, 2, f"{where}.sensing_area_m")
        _check_len(self.taxel_grid, 2, f"{where}.taxel_grid")
        _require(all(int(n) >= 2 for n in self.taxel_grid), f"{where}.taxel_grid", "need >= 2 taxels per axis")
        _require(self.gel_thickness_m > 0, f"{where}.gel_thickness_m", "must be > 0")
        _require(len(self.pad_names) == 2, f"{where}.pad_names", "expected two pads")


@dataclasses.dataclass
class D415Config:
    profile: dict
    intrinsics: dict
    depth_range_m: list[float]
    noise: dict
    mount: dict
    renderer: str = "open3d_raycast"

    def validate(self, where: str) -> None:
        for key in ("width", "height", "fps"):
            _require(key in self.profile and self.profile[key] > 0, f"{where}.profile.{key}", "must be > 0")
        for key in ("fx", "fy", "cx", "cy"):
            _require(key in self.intrinsics, f"{where}.intrinsics.{key}", "missing")
        _check_len(self.mount.get("position_m"), 3, f"{where}.mount.position_m")
        _check_len(self.mount.get("look_at_m"), 3, f"{where}.mount.look_at_m")
        _require(self.renderer in ("open3d_raycast", "pybullet_tiny"), f"{where}.renderer",
                 "must be open3d_raycast or pybullet_tiny")


@dataclasses.dataclass
class WorldConfig:
    table_size_m: list[float]
    table_center_xy_m: list[float]
    gravity_m_s2: float


@dataclasses.dataclass
class SensorsConfig:
    gelsight_mini: GelSightConfig
    d415: D415Config
    world: WorldConfig


@dataclasses.dataclass
class CellConfig:
    robot: RobotConfig
    sensors: SensorsConfig


_DATACLASS_REGISTRY = {cls.__name__: cls for cls in (
    UR5Config, GripperConfig, ControlConfig, RobotConfig, GelSightConfig, D415Config, WorldConfig,
    SensorsConfig, CellConfig)}


def load_cell_config(directory: Path | None = None) -> CellConfig:
    """Load and validate config/robot.yaml and config/sensors.yaml."""
    directory = Path(directory) if directory is not None else config_dir()
    robot = build_dataclass(RobotConfig, load_yaml(directory / "robot.yaml"), "robot.yaml")
    sensors = build_dataclass(SensorsConfig, load_yaml(directory / "sensors.yaml"), "sensors.yaml")
    return CellConfig(robot=robot, sensors=sensors)
