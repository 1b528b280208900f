"""Typed, validated configuration of the simulated cell, loaded from config/*.yaml."""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any

from sim_bridge import resources
from sim_bridge.validation import ConfigError, boolean, check_value, integer, load_yaml_file, number, number_list

# the checkout (installed: site-packages); data files are found through sim_bridge.resources, not from here
REPO_ROOT = Path(__file__).resolve().parent.parent


def config_dir() -> Path:
    """The config directory: $VTDP_CONFIG_DIR, the installed share/vtdp_ros/config, or the checkout's
    (sim_bridge.resources: the order and the error listing the places searched)."""
    return resources.config_dir()


def load_yaml(path: Path) -> dict[str, Any]:
    """A config mapping; syntax errors (file:line), non-mappings and NaN/inf anywhere raise ConfigError."""
    return load_yaml_file(path)


def build_dataclass(cls: type, data: Any, where: str) -> Any:
    """Construct dataclass ``cls`` from a mapping, naming the offending field on any mismatch."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(fields)
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {sorted(unknown)}")
    hints = typing.get_type_hints(cls)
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
        else:
            # types from the annotations: a string where a number belongs is named here, not deep in PyBullet
            value = check_value(hints[name], value, f"{where}.{name}")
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
    number_list(value, where, length=n)


def _positive(instance: Any, names: tuple[str, ...], where: str, *, allow_zero: bool = False) -> None:
    """Sizes, rates, stiffnesses, limits: > 0 (>= 0 with allow_zero), where 0 or less makes no sense."""
    for name in names:
        if allow_zero:
            number(getattr(instance, name), f"{where}.{name}", ge=0)
        else:
            number(getattr(instance, name), f"{where}.{name}", gt=0)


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
        number_list(self.joint_max_torque_nm, f"{where}.joint_max_torque_nm", length=6, gt=0)
        for i, (low, high) in enumerate(zip(self.joint_lower_rad, self.joint_upper_rad, strict=True)):
            _require(low < high, f"{where}.joint_upper_rad[{i}]", f"expected > joint_lower_rad[{i}] ({low})")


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
        _positive(self, ("finger_stiffness_n_m", "finger_speed_m_s", "finger_mass_kg"), where)
        _positive(self, ("tcp_offset_from_tool0_m", "finger_damping_n_s_m"), where, allow_zero=True)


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
        _positive(self, ("max_translation_m", "max_rotation_rad", "max_gripper_delta_m", "ik_iterations",
                         "reanchor_error_m"), where)
        _positive(self, ("ik_damping",), where, allow_zero=True)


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
    # Winkler foundation: normal force = k_w x integral of penetration depth over the contact area (N/m^3).
    # 1.8e7 keeps a flat face as stiff as the per-point contact_stiffness_n_m made it (measured: 1.77e7).
    winkler_stiffness_n_m3: float = 1.8e7

    def validate(self, where: str) -> None:
        _check_len(self.sensing_area_m, 2, f"{where}.sensing_area_m")
        _check_len(self.taxel_grid, 2, f"{where}.taxel_grid")
        _require(all(int(n) >= 2 for n in self.taxel_grid), f"{where}.taxel_grid", "need >= 2 taxels per axis")
        _require(self.gel_thickness_m > 0, f"{where}.gel_thickness_m", "must be > 0")
        number_list(self.sensing_area_m, f"{where}.sensing_area_m", length=2, gt=0)
        _positive(self, ("contact_stiffness_n_m",), where)
        _positive(self, ("contact_damping_n_s_m", "friction"), where, allow_zero=True)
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
            _require(key in self.profile, f"{where}.profile.{key}", "missing")
            integer(self.profile[key], f"{where}.profile.{key}", gt=0)
        for key in ("fx", "fy", "cx", "cy"):
            _require(key in self.intrinsics, f"{where}.intrinsics.{key}", "missing")
            number(self.intrinsics[key], f"{where}.intrinsics.{key}", **({"gt": 0} if key in ("fx", "fy") else {}))
        near, far = number_list(self.depth_range_m, f"{where}.depth_range_m", length=2, gt=0)
        _require(near < far, f"{where}.depth_range_m", f"expected near < far, got {self.depth_range_m}")
        if "enabled" in self.noise:
            boolean(self.noise["enabled"], f"{where}.noise.enabled")
        for key in ("subpixel_rms_px", "baseline_m"):
            if key in self.noise:
                bound = {"ge": 0} if key == "subpixel_rms_px" else {"gt": 0}
                number(self.noise[key], f"{where}.noise.{key}", **bound)
        _check_len(self.mount.get("position_m"), 3, f"{where}.mount.position_m")
        _check_len(self.mount.get("look_at_m"), 3, f"{where}.mount.look_at_m")
        _require(self.renderer in ("open3d_raycast", "pybullet_tiny"), f"{where}.renderer",
                 "must be open3d_raycast or pybullet_tiny")


@dataclasses.dataclass
class WorldConfig:
    table_size_m: list[float]
    table_center_xy_m: list[float]
    gravity_m_s2: float

    def validate(self, where: str) -> None:
        number_list(self.table_size_m, f"{where}.table_size_m", length=3, gt=0)
        number_list(self.table_center_xy_m, f"{where}.table_center_xy_m", length=2)
        number(self.gravity_m_s2, f"{where}.gravity_m_s2", gt=0)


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
