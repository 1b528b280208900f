"""Typed task configuration (config/tasks/<NAME>.yaml), validated with errors that name the bad field.

Every randomized quantity is a `Range` written as ``[low, high]`` in YAML; a fixed value is a range
with low == high. Geometry blocks map one-to-one onto the object specs of sim_bridge.objects, so a
misspelt geometry key is reported with its full path (e.g. ``CP.yaml: cabinet.geometry.travel``).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim_bridge.config import ConfigError, config_dir, load_yaml
from sim_bridge.objects import BowlSpec, CabinetSpec, CupSpec, LidBoxSpec

TASK_NAMES = ("OS", "OP", "CP", "PB")


@dataclass(frozen=True)
class Range:
    """Closed interval [low, high] sampled uniformly; low == high is a fixed value."""

    low: float
    high: float

    def sample(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high)) if self.high > self.low else float(self.low)

    def contains(self, value: float, tolerance: float = 1e-9) -> bool:
        return self.low - tolerance <= value <= self.high + tolerance


@dataclass
class Placement:
    """Where an object starts on the table (base frame): x, y of its origin and yaw about z."""

    x_m: Range
    y_m: Range
    yaw_rad: Range


@dataclass
class RigidObjectConfig:
    """A free box (block to stack, object to place)."""

    size_m: list[float]
    size_scale: Range     # uniform scale of size_m
    mass_kg: Range
    friction: Range
    placement: Placement
    rgba: list[float]

    def validate(self, where: str) -> None:
        _require(len(self.size_m) == 3 and all(v > 0 for v in self.size_m), f"{where}.size_m",
                 "expected 3 positive numbers")
        _require(self.size_scale.low > 0, f"{where}.size_scale", "must be > 0")
        _require(self.mass_kg.low > 0, f"{where}.mass_kg", "must be > 0")
        _require(self.friction.low >= 0, f"{where}.friction", "must be >= 0")
        _require(len(self.rgba) == 4, f"{where}.rgba", "expected 4 numbers")


@dataclass
class PlatformConfig:
    size_m: list[float]
    friction: Range
    placement: Placement

    def validate(self, where: str) -> None:
        _require(len(self.size_m) == 3 and all(v > 0 for v in self.size_m), f"{where}.size_m",
                 "expected 3 positive numbers")


@dataclass
class LidBoxConfig:
    geometry: LidBoxSpec
    lid_mass_kg: Range
    hinge_friction_nm: Range
    placement: Placement


@dataclass
class CabinetConfig:
    geometry: CabinetSpec
    slide_friction_n: Range
    drawer_mass_kg: Range
    placement: Placement


@dataclass
class CupConfig:
    geometry: CupSpec
    mass_kg: Range
    friction: Range
    ball_mass_kg: Range
    placement: Placement


@dataclass
class BowlConfig:
    geometry: BowlSpec
    placement: Placement


@dataclass
class PlaceSuccess:
    """Thresholds shared by 'put X on/in Y' goals."""

    lift_height_m: float           # object bottom this far above the table = lifted (sub-goal)
    rest_speed_m_s: float          # object slower than this = at rest
    max_tilt_rad: float            # object within this tilt of upright = placed, not tipped over
    inside_margin_m: float         # object centre this far inside the container walls / platform edge

    def validate(self, where: str) -> None:
        _positive_fields(self, where, allow_zero=("inside_margin_m",))


@dataclass
class OSSuccess(PlaceSuccess):
    z_tolerance_m: float = 0.01    # block bottom within this of the platform top = resting on it


@dataclass
class OPSuccess(PlaceSuccess):
    lid_open_rad: float = 1.2      # lid angle for the 'lid open' sub-goal


@dataclass
class CPSuccess(PlaceSuccess):
    drawer_open_m: float = 0.10    # opening for the 'drawer open' sub-goal


@dataclass
class PBSuccess:
    lift_height_m: float           # cup bottom above the table = lifted
    above_bowl_clearance_m: float  # cup bottom this far above the bowl rim = 'cup above bowl'
    above_bowl_radius_m: float     # cup axis within this horizontal distance of the bowl centre
    ball_rest_speed_m_s: float     # ball slower than this inside the bowl = poured

    def validate(self, where: str) -> None:
        _positive_fields(self, where)


@dataclass
class OSConfig:
    name: str
    instruction: str
    max_steps: int
    block: RigidObjectConfig
    platform: PlatformConfig
    success: OSSuccess


@dataclass
class OPConfig:
    name: str
    instruction: str
    max_steps: int
    box: LidBoxConfig
    object: RigidObjectConfig
    success: OPSuccess


@dataclass
class CPConfig:
    name: str
    instruction: str
    max_steps: int
    cabinet: CabinetConfig
    object: RigidObjectConfig
    success: CPSuccess


@dataclass
class PBConfig:
    name: str
    instruction: str
    max_steps: int
    cup: CupConfig
    bowl: BowlConfig
    success: PBSuccess


TaskConfig = OSConfig | OPConfig | CPConfig | PBConfig
CONFIG_CLASSES: dict[str, type] = {"OS": OSConfig, "OP": OPConfig, "CP": CPConfig, "PB": PBConfig}


# ---- building -----------------------------------------------------------------------------------------
def _require(condition: bool, where: str, message: str) -> None:
    if not condition:
        raise ConfigError(f"{where}: {message}")


def _positive_fields(instance: Any, where: str, allow_zero: tuple[str, ...] = ()) -> None:
    """Success thresholds: every float field > 0 (>= 0 for those in allow_zero); 0 or less makes no sense."""
    for field in dataclasses.fields(instance):
        value = getattr(instance, field.name)
        if isinstance(value, float):
            minimum_ok = value >= 0 if field.name in allow_zero else value > 0
            _require(minimum_ok, f"{where}.{field.name}",
                     f"expected a number {'>=' if field.name in allow_zero else '>'} 0, got {value}")


def _is_number(value: Any) -> bool:
    # np.isfinite raises on an int beyond int64 (10**30 in a YAML file); an int past the float range is no number
    if isinstance(value, int) and not isinstance(value, bool):
        return abs(value) <= sys.float_info.max
    return isinstance(value, float) and math.isfinite(value)


def _convert(hint: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if hint is Range:
        _require(isinstance(value, (list, tuple)) and len(value) == 2 and all(_is_number(v) for v in value),
                 where, f"expected a range [low, high] of two numbers, got {value!r}")
        _require(value[0] <= value[1], where, f"range low {value[0]} > high {value[1]}")
        return Range(float(value[0]), float(value[1]))
    if dataclasses.is_dataclass(hint):
        return build(hint, value, where)
    if hint is float:
        _require(_is_number(value), where, f"expected a number, got {value!r}")
        return float(value)
    if hint is int:
        _require(isinstance(value, int) and not isinstance(value, bool), where, f"expected an integer, got {value!r}")
        return value
    if hint is bool:
        _require(isinstance(value, bool), where, f"expected true or false, got {value!r}")
        return value
    if hint is str:
        _require(isinstance(value, str) and value.strip() != "", where, f"expected a non-empty string, got {value!r}")
        return value
    if origin in (list, tuple):
        _require(isinstance(value, (list, tuple)), where, f"expected a list, got {value!r}")
        args = typing.get_args(hint)
        if origin is tuple and args and args[-1] is not Ellipsis:
            _require(len(value) == len(args), where, f"expected {len(args)} entries, got {len(value)}")
            return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
        item = args[0] if args else Any
        items = [_convert(item, v, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin in (typing.Union, types.UnionType):
        errors = []
        for option in typing.get_args(hint):
            try:
                return _convert(option, value, where)
            except ConfigError as error:
                errors.append(str(error))
        raise ConfigError(errors[0])
    return value


def build(cls: type, data: Any, where: str) -> Any:
    """Construct dataclass ``cls`` from a mapping; every error message starts with the field's path."""
    _require(isinstance(data, dict), where, f"expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    _require(not unknown, f"{where}.{unknown[0]}" if unknown else where,
             f"unknown field (expected one of {sorted(fields)})")
    kwargs = {}
    for name, field in fields.items():
        path = f"{where}.{name}"
        if name not in data:
            _require(field.default is not dataclasses.MISSING or field.default_factory is not dataclasses.MISSING,
                     path, "missing required field")
            continue
        kwargs[name] = _convert(hints[name], data[name], path)
    instance = cls(**kwargs)
    validate = getattr(instance, "validate", None)
    if validate is not None:
        validate(where)
    return instance


def load_task_config(name: str, directory: Path | None = None) -> TaskConfig:
    """Load and validate config/tasks/<name>.yaml (name is one of TASK_NAMES)."""
    if name not in CONFIG_CLASSES:
        raise ConfigError(f"task: unknown task name {name!r} (expected one of {', '.join(TASK_NAMES)})")
    directory = Path(directory) if directory is not None else config_dir() / "tasks"
    path = directory / f"{name}.yaml"
    config = build(CONFIG_CLASSES[name], load_yaml(path), path.name)
    _require(config.name == name, f"{path.name}.name", f"is {config.name!r} but the file is for task {name!r}")
    _require(config.max_steps > 0, f"{path.name}.max_steps", "must be > 0")
    return config


def config_from_dict(name: str, data: dict[str, Any], where: str | None = None) -> TaskConfig:
    """Build a task config from an in-memory mapping (tests, sweeps)."""
    if name not in CONFIG_CLASSES:
        raise ConfigError(f"task: unknown task name {name!r} (expected one of {', '.join(TASK_NAMES)})")
    return build(CONFIG_CLASSES[name], data, where or f"{name}.yaml")
