"""Sim-to-real alignment for deploying VT-DP on the real cell (the paper: "linear transformations to real-world
proprioceptive measurements to align with simulation observations"; GelSight data "aligned with simulated tactile
point clouds").

- :class:`ProprioAlignment`: per state dimension (vtdp_ros.policy.dataset.STATE_NAMES) ``sim = scale * real +
  offset``, fitted by least squares from paired samples (`vtdp calibrate proprio`), applied by policy_node
  (parameter ``proprio_alignment``);
- :class:`TactileAlignment`: per pad, the measured depth ``d' = depth_scale * d + depth_offset_m`` (taxels whose
  aligned depth is <= 0 leave the cloud), then a rigid transform of the pad frame (a sensor mounted rotated or
  offset from the simulated pad), applied by twin_merger_node (parameter ``tactile_alignment``) before the pads
  go to base.

Files: YAML under config/calibration/ (the committed ones are the identity), validated by sim_bridge.validation.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from sim_bridge.validation import ConfigError, check_keys, load_yaml_file, mapping, number, number_list, require_key

PAD_SIDES = ("left", "right")


def _state_names() -> list[str]:
    from vtdp_ros.policy.dataset import STATE_NAMES

    return list(STATE_NAMES)


# ---- proprioception -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ProprioAlignment:
    scale: np.ndarray   # (22,)
    offset: np.ndarray  # (22,)

    @classmethod
    def identity(cls, n: int | None = None) -> ProprioAlignment:
        n = len(_state_names()) if n is None else n
        return cls(np.ones(n), np.zeros(n))

    def apply(self, state: np.ndarray) -> np.ndarray:
        state = np.asarray(state, np.float64)
        if state.shape[-1] != len(self.scale):
            raise ValueError(f"state has {state.shape[-1]} dimensions, the alignment {len(self.scale)}")
        return (state * self.scale + self.offset).astype(np.float32)

    @classmethod
    def fit(cls, real: np.ndarray, sim: np.ndarray, min_std: float = 1e-6) -> tuple[ProprioAlignment, np.ndarray]:
        """Least squares per dimension from paired (N, D) samples; a dimension that does not vary in the real
        samples keeps scale 1 (only its offset is fitted). Returns the alignment and the RMS residual per dim."""
        real = np.asarray(real, np.float64)
        sim = np.asarray(sim, np.float64)
        if real.ndim != 2 or real.shape != sim.shape:
            raise ValueError(f"paired samples must be two (N, D) arrays of the same shape, got {real.shape} / "
                             f"{sim.shape}")
        if len(real) < 2:
            raise ValueError(f"need at least 2 paired samples, got {len(real)}")
        if not (np.isfinite(real).all() and np.isfinite(sim).all()):
            raise ValueError("paired samples contain NaN or inf")
        scale = np.ones(real.shape[1])
        offset = np.zeros(real.shape[1])
        for k in range(real.shape[1]):
            x, y = real[:, k], sim[:, k]
            if x.std() > min_std:
                scale[k], offset[k] = np.polyfit(x, y, 1)
            else:
                offset[k] = float(np.mean(y - x))
        residual = np.sqrt(np.mean((real * scale + offset - sim) ** 2, axis=0))
        return cls(scale, offset), residual

    def save(self, path: str | Path, residual: np.ndarray | None = None, n_samples: int | None = None) -> Path:
        names = _state_names()
        if len(names) != len(self.scale):
            raise ValueError(f"alignment has {len(self.scale)} dimensions, the state {len(names)}")
        rows = {}
        for k, name in enumerate(names):
            row = {"scale": round(float(self.scale[k]), 8), "offset": round(float(self.offset[k]), 8)}
            if residual is not None:
                row["rms_residual"] = round(float(residual[k]), 8)
            rows[name] = row
        data = {"proprio": rows}
        if n_samples is not None:
            data["samples"] = int(n_samples)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("# real -> sim proprioception, per state dimension: sim = scale * real + offset "
                        "(`vtdp calibrate proprio`)\n" + yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
        return path


def load_proprio_alignment(path: str | Path) -> ProprioAlignment:
    """A ProprioAlignment from its YAML (every state dimension by name; a missing or unknown one is an error)."""
    label = Path(path).name
    data = load_yaml_file(path)
    check_keys(data, ("proprio", "samples"), label)
    rows = mapping(require_key(data, "proprio", label), f"{label}: proprio")
    names = _state_names()
    check_keys(rows, names, f"{label}: proprio")
    scale, offset = [], []
    for name in names:
        where = f"{label}: proprio.{name}"
        row = mapping(require_key(rows, name, f"{label}: proprio"), where)
        check_keys(row, ("scale", "offset", "rms_residual"), where)
        scale.append(number(require_key(row, "scale", where), f"{where}.scale"))
        offset.append(number(require_key(row, "offset", where), f"{where}.offset"))
    return ProprioAlignment(np.asarray(scale), np.asarray(offset))


# ---- tactile ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PadAlignment:
    depth_scale: float = 1.0
    depth_offset_m: float = 0.0
    transform: np.ndarray = None  # type: ignore[assignment]  # (4, 4) real pad frame -> sim pad frame

    def __post_init__(self) -> None:
        if self.transform is None:
            object.__setattr__(self, "transform", np.eye(4))


@dataclass(frozen=True)
class TactileAlignment:
    pads: dict[str, PadAlignment]

    def apply(self, side: str, points_pad: np.ndarray) -> np.ndarray:
        """(N, 3) real pad cloud (x, y, -depth) -> the sim pad's layout (taxels out of contact dropped)."""
        pad = self.pads.get(side)
        points = np.asarray(points_pad, np.float32).reshape(-1, 3)
        if pad is None:
            return points
        depth = -points[:, 2].astype(np.float64) * pad.depth_scale + pad.depth_offset_m
        keep = depth > 0
        aligned = np.column_stack([points[keep, :2], -depth[keep]])
        r, t = pad.transform[:3, :3], pad.transform[:3, 3]
        return (aligned @ r.T + t).astype(np.float32)


def load_tactile_alignment(path: str | Path) -> TactileAlignment:
    """``tactile: {left: {depth_scale, depth_offset_m, position_m, quat_xyzw}, right: {...}}``."""
    label = Path(path).name
    data = load_yaml_file(path)
    check_keys(data, ("tactile",), label)
    sides = mapping(require_key(data, "tactile", label), f"{label}: tactile")
    check_keys(sides, PAD_SIDES, f"{label}: tactile")
    pads = {}
    for side, row in sides.items():
        where = f"{label}: tactile.{side}"
        row = mapping(row, where)
        check_keys(row, ("depth_scale", "depth_offset_m", "position_m", "quat_xyzw"), where)
        scale = number(row.get("depth_scale", 1.0), f"{where}.depth_scale", gt=0)
        offset = number(row.get("depth_offset_m", 0.0), f"{where}.depth_offset_m")
        position = number_list(row.get("position_m", [0.0, 0.0, 0.0]), f"{where}.position_m", length=3)
        quat = np.asarray(number_list(row.get("quat_xyzw", [0.0, 0.0, 0.0, 1.0]), f"{where}.quat_xyzw", length=4))
        if abs(float(np.linalg.norm(quat)) - 1.0) > 1e-3:
            raise ConfigError(f"{where}.quat_xyzw: expected a unit quaternion, got norm {np.linalg.norm(quat):.4f}")
        transform = np.eye(4)
        transform[:3, :3] = Rotation.from_quat(quat / np.linalg.norm(quat)).as_matrix()
        transform[:3, 3] = position
        pads[side] = PadAlignment(scale, offset, transform)
    return TactileAlignment(pads)
