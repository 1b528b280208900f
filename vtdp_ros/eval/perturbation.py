"""`vtdp policy eval --perturb`: the scene drawn outside the training ranges, and extra sensor noise.

Scene: every ``Placement`` (x_m, y_m, yaw_rad) and every ``size_scale`` range of the task config is widened
about its centre (``range_factor``, ``size_factor``) and shifted (``shift_*``); the episode's scene is built
from that config (same seed, so the same draw order). Each episode records which drawn values fell outside
the *training* ranges (config/tasks/<T>.yaml), so the JSON says how far out of distribution the run was.
Sensors: Gaussian noise on the observation the policy sees (visual and tactile clouds, TCP position and
orientation, gripper width, pad wrenches), seeded per episode; the simulator itself is not disturbed.
Settings: config/policy/perturb.yaml (checked by sim_bridge.validation: unknown keys, non-numbers, negatives).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim_bridge.validation import check_keys, load_yaml_file, mapping, number

PLACEMENT_AXES = ("x_m", "y_m", "yaw_rad")


@dataclass(frozen=True)
class ScenePerturbation:
    range_factor: float = 1.5    # placement ranges: half-width multiplied by this (1 = unchanged)
    shift_x_m: float = 0.0
    shift_y_m: float = 0.0
    shift_yaw_rad: float = 0.0
    size_factor: float = 1.5     # size_scale ranges: half-width multiplied by this


@dataclass(frozen=True)
class SensorNoise:
    point_cloud_std_m: float = 0.002
    tactile_std_m: float = 0.0005
    tcp_position_std_m: float = 0.001
    tcp_rotation_std_rad: float = 0.01
    gripper_width_std_m: float = 0.0005
    pad_force_std_n: float = 0.05
    pad_torque_std_nm: float = 0.0005


@dataclass(frozen=True)
class Perturbation:
    scene: ScenePerturbation = ScenePerturbation()
    noise: SensorNoise = SensorNoise()
    source: str = "defaults"

    def to_dict(self) -> dict[str, Any]:
        return {"scene": dataclasses.asdict(self.scene), "noise": dataclasses.asdict(self.noise),
                "source": self.source}


def default_perturbation_path() -> Path:
    from sim_bridge.config import config_dir

    return config_dir() / "policy" / "perturb.yaml"


def load_perturbation(path: str | Path | None = None) -> Perturbation:
    """config/policy/perturb.yaml (or ``path``); every bad value is a ConfigError naming file and key."""
    path = Path(path) if path is not None else default_perturbation_path()
    data = load_yaml_file(path)
    check_keys(data, ("scene", "noise"), path.name)
    sections: dict[str, Any] = {}
    for key, cls in (("scene", ScenePerturbation), ("noise", SensorNoise)):
        where = f"{path.name}: {key}"
        section = mapping(data.get(key), where, allow_none=True)
        names = [f.name for f in dataclasses.fields(cls)]
        check_keys(section, names, where)
        values = {}
        for name, value in section.items():
            if name.startswith("shift_"):
                values[name] = number(value, f"{where}.{name}")
            elif name.endswith("_factor"):
                values[name] = number(value, f"{where}.{name}", ge=1.0)  # < 1 would shrink into the training range
            else:
                values[name] = number(value, f"{where}.{name}", ge=0.0)
        sections[key] = cls(**values)
    return Perturbation(sections["scene"], sections["noise"], str(path))


# ---- scene -----------------------------------------------------------------------------------------------
def _widen(value_range: Any, factor: float, shift: float) -> Any:
    from sim_bridge.tasks.config import Range

    centre, half = (value_range.low + value_range.high) / 2, (value_range.high - value_range.low) / 2 * factor
    return Range(centre - half + shift, centre + half + shift)


def perturbed_task_config(task: str, scene: ScenePerturbation, directory: Path | None = None
                          ) -> tuple[Any, dict[str, Any], dict[str, dict[str, list[float]]]]:
    """(perturbed config, training ranges by draw name, {draw name: {"train": [lo, hi], "eval": [lo, hi]}}).

    Draw names are those of ``Task.draw`` (``block.x_m``, ``object.size_scale``, ...): the config field of the
    object, then the range's name."""
    from sim_bridge.tasks.config import Placement, Range, load_task_config

    config = load_task_config(task, directory)  # a fresh copy, modified in place (Range itself is frozen)
    shifts = {"x_m": scene.shift_x_m, "y_m": scene.shift_y_m, "yaw_rad": scene.shift_yaw_rad}
    train: dict[str, Any] = {}
    changes: dict[str, dict[str, list[float]]] = {}
    for field in dataclasses.fields(config):
        part = getattr(config, field.name)
        if not dataclasses.is_dataclass(part):
            continue
        for sub in dataclasses.fields(part):
            value = getattr(part, sub.name)
            if isinstance(value, Placement):
                for axis in PLACEMENT_AXES:
                    name, old = f"{field.name}.{axis}", getattr(value, axis)
                    if axis == "yaw_rad" and old.high - old.low >= 2 * np.pi - 1e-3:
                        continue  # a full turn already (PB's cup): nothing lies outside it
                    new = _widen(old, scene.range_factor, shifts[axis])
                    setattr(value, axis, new)
                    train[name] = old
                    changes[name] = {"train": [old.low, old.high], "eval": [round(new.low, 6), round(new.high, 6)]}
            elif sub.name == "size_scale" and isinstance(value, Range):
                name = f"{field.name}.size_scale"
                new = _widen(value, scene.size_factor, 0.0)
                if new.low <= 0:
                    raise ValueError(f"perturbation size_factor {scene.size_factor}: {task} {name} would reach "
                                     f"{new.low:.3f} (sizes must stay > 0)")
                setattr(part, sub.name, new)
                train[name] = value
                changes[name] = {"train": [value.low, value.high], "eval": [round(new.low, 6), round(new.high, 6)]}
    return config, train, changes


def out_of_range(sampled: dict[str, float], train: dict[str, Any]) -> list[str]:
    """The drawn values (names) that lie outside their training range."""
    return sorted(name for name, value in sampled.items() if name in train and not train[name].contains(value))


@dataclass
class PerturbedTask:
    """What an evaluation process needs: the widened task config, the training ranges, the noise settings."""

    task: str
    perturbation: Perturbation
    config: Any
    train_ranges: dict[str, Any]
    changes: dict[str, dict[str, list[float]]]

    @property
    def noise(self) -> SensorNoise:
        return self.perturbation.noise

    @classmethod
    def build(cls, task: str, perturbation: Perturbation) -> PerturbedTask:
        config, train, changes = perturbed_task_config(task, perturbation.scene)
        return cls(task, perturbation, config, train, changes)

    def describe(self, out_of_range_per_episode: list[list[str]]) -> dict[str, Any]:
        """The eval JSON's "perturbation": settings, every changed range, how many episodes left the training
        ranges (and which values did, per episode in seed order)."""
        return {**self.perturbation.to_dict(), "ranges": self.changes,
                "unchanged": "fixed geometry (box, cabinet, cup, bowl specs) and full-turn yaw ranges",
                "episodes_out_of_range": sum(bool(names) for names in out_of_range_per_episode),
                "out_of_range": out_of_range_per_episode}


# ---- sensors ---------------------------------------------------------------------------------------------
class ObservationNoise:
    """Adds the configured noise to one step's observation (dataset layout: point_cloud, tactile_point_cloud,
    state in STATE_NAMES order); deterministic for a seed."""

    def __init__(self, noise: SensorNoise, seed: int) -> None:
        self.noise = noise
        self.rng = np.random.default_rng([int(seed), 0x5E5])  # apart from the scene's and the sampler's streams

    def __call__(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        from scipy.spatial.transform import Rotation

        n, out = self.noise, dict(obs)
        for key, std in (("point_cloud", n.point_cloud_std_m), ("tactile_point_cloud", n.tactile_std_m)):
            if key in out and std > 0:
                cloud = np.asarray(out[key], np.float32)
                out[key] = (cloud + self.rng.normal(0.0, std, cloud.shape)).astype(np.float32)
        state = np.array(out["state"], np.float64)
        if state.shape != (22,):
            raise ValueError(f"observation state must be (22,) (STATE_NAMES), got {state.shape}")
        state[0:3] += self.rng.normal(0.0, n.tcp_position_std_m, 3)
        if n.tcp_rotation_std_rad > 0:
            # columns 3..8: the first two columns of R; a small random rotation keeps them orthonormal
            matrix = np.stack([state[3:6], state[6:9], np.cross(state[3:6], state[6:9])], axis=1)
            delta = Rotation.from_rotvec(self.rng.normal(0.0, n.tcp_rotation_std_rad, 3)).as_matrix()
            rotated = delta @ matrix
            state[3:6], state[6:9] = rotated[:, 0], rotated[:, 1]
        state[9] += self.rng.normal(0.0, n.gripper_width_std_m)
        for start in (10, 16):  # per pad: fx fy fz (N), tx ty tz (N m)
            state[start:start + 3] += self.rng.normal(0.0, n.pad_force_std_n, 3)
            state[start + 3:start + 6] += self.rng.normal(0.0, n.pad_torque_std_nm, 3)
        out["state"] = state.astype(np.float32)
        return out
