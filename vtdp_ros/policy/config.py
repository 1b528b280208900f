"""Typed policy configs (config/policy/*.yaml), validated at load with errors that name the key."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import yaml


class PolicyConfigError(ValueError):
    """A policy config is missing a key, has an unknown one, or holds a bad value."""


# method -> the observation keys its encoders read (the modality table of the paper)
METHOD_OBS_KEYS: dict[str, tuple[str, ...]] = {
    "vtdp": ("point_cloud", "tactile_point_cloud", "state"),
    "dp3": ("point_cloud", "state"),
    "rgb_tactile": ("img", "tactile_point_cloud", "state"),
    "rgb": ("img", "state"),
}


CLOUD_FRAMES = ("base", "tcp")
# "delta": the gripper action is the step's change of the width target (every checkpoint before 2026-12-25);
# "target": the absolute width target itself (diffusion_policy's position-control finding, applied to the one
# action whose integrated value the observation does not show: the gripper's commanded width)
GRIPPER_ACTIONS = ("delta", "target")


@dataclasses.dataclass(frozen=True)
class EncoderConfig:
    point_mlp: tuple[int, ...] = (64, 128, 256)     # DP3 per-point MLP widths (then max-pool)
    point_out: int = 64                              # visual cloud feature
    tactile_mlp: tuple[int, ...] = (64, 128, 256)
    tactile_out: int = 64
    state_mlp: tuple[int, ...] = (64,)
    state_out: int = 64
    image_channels: tuple[int, ...] = (32, 64, 128)  # ResNet-ish stages (GroupNorm), then spatial softmax
    image_out: int = 64
    image_size: int = 96
    # "base": clouds enter the encoders in the robot base frame (DP3); "tcp": centred on the TCP position of the
    # same step (state[:3]) first, so a target's offset from the gripper is what the per-point MLP sees
    cloud_frame: str = "base"


@dataclasses.dataclass(frozen=True)
class TransformerConfig:
    n_emb: int = 256
    n_heads: int = 4
    n_cond_layers: int = 4       # observation encoder (run once per prediction, cached)
    n_layers: int = 8            # noise-prediction decoder over the action tokens (run every denoising step)
    ffn_mult: int = 4
    dropout: float = 0.1


@dataclasses.dataclass(frozen=True)
class DiffusionConfig:
    num_train_timesteps: int = 100
    num_inference_steps: int = 10
    beta_schedule: str = "squaredcos_cap_v2"
    prediction_type: str = "epsilon"
    clip_sample: bool = True


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    batch_size: int = 64
    lr: float = 1.0e-4
    weight_decay: float = 1.0e-3
    epochs: int = 100
    warmup_steps: int = 500
    ema_decay: float = 0.995
    val_ratio: float = 0.1
    checkpoint_every_epochs: int = 10
    val_every_epochs: int = 1
    seed: int = 0
    num_threads: int = 2
    max_steps_per_epoch: int = 0   # 0 = a full pass over the training windows


@dataclasses.dataclass(frozen=True)
class PolicyConfig:
    method: str = "vtdp"
    horizon: int = 8
    n_obs_steps: int = 2
    n_pred_actions: int = 5      # actions of the chunk from the current step on that the policy commits to
    n_action_steps: int = 2      # of which this many execute before the next prediction
    gripper_action: str = "delta"  # GRIPPER_ACTIONS; the runner turns a target back into the step's delta
    # inference only: ACT's temporal ensembling, the weight decay m >= 0 over the predictions covering a step
    # (vtdp_ros.policy.runner); null: off. Travels in the checkpoint; `vtdp policy eval --temporal-ensemble` overrides
    temporal_ensemble: float | None = None
    encoder: EncoderConfig = EncoderConfig()
    transformer: TransformerConfig = TransformerConfig()
    diffusion: DiffusionConfig = DiffusionConfig()
    train: TrainConfig = TrainConfig()

    @property
    def obs_keys(self) -> tuple[str, ...]:
        return METHOD_OBS_KEYS[self.method]

    def validate(self) -> PolicyConfig:
        def need(ok: bool, key: str, message: str) -> None:
            if not ok:
                raise PolicyConfigError(f"{key}: {message}")

        need(self.method in METHOD_OBS_KEYS, "method", f"unknown {self.method!r}; known: {sorted(METHOD_OBS_KEYS)}")
        need(self.horizon >= 1, "horizon", "must be >= 1")
        need(1 <= self.n_obs_steps <= self.horizon, "n_obs_steps", "must be in [1, horizon]")
        need(1 <= self.n_pred_actions <= self.horizon - self.n_obs_steps + 1, "n_pred_actions",
             "must be in [1, horizon - n_obs_steps + 1]")
        need(1 <= self.n_action_steps <= self.n_pred_actions, "n_action_steps", "must be in [1, n_pred_actions]")
        need(self.gripper_action in GRIPPER_ACTIONS, "gripper_action",
             f"one of {list(GRIPPER_ACTIONS)}, got {self.gripper_action!r}")
        need(self.temporal_ensemble is None or (math.isfinite(self.temporal_ensemble) and self.temporal_ensemble >= 0),
             "temporal_ensemble", f"null (off) or a weight decay >= 0, got {self.temporal_ensemble!r}")
        t = self.transformer
        need(t.n_emb > 0 and t.n_heads > 0 and t.n_emb % t.n_heads == 0, "transformer.n_emb",
             "must be a positive multiple of n_heads")
        need(t.n_layers >= 1 and t.n_cond_layers >= 0 and t.ffn_mult >= 1, "transformer.n_layers",
             "need n_layers >= 1, n_cond_layers >= 0, ffn_mult >= 1")
        need(0.0 <= t.dropout < 1.0, "transformer.dropout", "must be in [0, 1)")
        d = self.diffusion
        need(d.num_train_timesteps >= 2, "diffusion.num_train_timesteps", "must be >= 2")
        need(1 <= d.num_inference_steps <= d.num_train_timesteps, "diffusion.num_inference_steps",
             "must be in [1, num_train_timesteps]")
        need(d.prediction_type in ("epsilon", "sample"), "diffusion.prediction_type", "epsilon or sample")
        e = self.encoder
        for key in ("point_mlp", "tactile_mlp", "state_mlp", "image_channels"):
            need(len(getattr(e, key)) >= 1 and all(w > 0 for w in getattr(e, key)), f"encoder.{key}",
                 "needs >= 1 positive width")
        need(e.image_size >= 16, "encoder.image_size", "must be >= 16")
        need(e.cloud_frame in CLOUD_FRAMES, "encoder.cloud_frame",
             f"one of {list(CLOUD_FRAMES)}, got {e.cloud_frame!r}")
        need(e.cloud_frame == "base" or "state" in self.obs_keys, "encoder.cloud_frame",
             "tcp needs the state (the TCP position) among the observation keys")
        r = self.train
        need(r.batch_size >= 1 and r.epochs >= 1 and r.lr > 0, "train", "need batch_size, epochs >= 1 and lr > 0")
        need(0.0 <= r.ema_decay < 1.0, "train.ema_decay", "must be in [0, 1)")
        need(0.0 <= r.val_ratio < 1.0, "train.val_ratio", "must be in [0, 1)")
        need(r.checkpoint_every_epochs >= 1 and r.val_every_epochs >= 1 and r.num_threads >= 1, "train",
             "checkpoint_every_epochs, val_every_epochs, num_threads must be >= 1")
        return self

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _build(cls: type, data: Any, where: str) -> Any:
    if not isinstance(data, dict):
        raise PolicyConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise PolicyConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(fields)}")
    kwargs = {}
    for name, value in data.items():
        default = fields[name].default
        key = f"{where}.{name}" if where else name
        if dataclasses.is_dataclass(default):
            kwargs[name] = _build(type(default), value, key)
        elif isinstance(default, tuple):
            if not isinstance(value, list | tuple) or not all(isinstance(v, int) for v in value):
                raise PolicyConfigError(f"{key}: expected a list of integers, got {value!r}")
            kwargs[name] = tuple(value)
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise PolicyConfigError(f"{key}: expected true/false, got {value!r}")
            kwargs[name] = value
        elif isinstance(default, int):
            if isinstance(value, bool) or not isinstance(value, int):
                raise PolicyConfigError(f"{key}: expected an integer, got {value!r}")
            kwargs[name] = value
        elif isinstance(default, float) or (default is None and value is not None):  # None: an optional number
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise PolicyConfigError(f"{key}: expected a number, got {value!r}")
            kwargs[name] = float(value)
        elif default is None:
            kwargs[name] = None
        else:
            if not isinstance(value, str):
                raise PolicyConfigError(f"{key}: expected a string, got {value!r}")
            kwargs[name] = value
    return cls(**kwargs)


def config_from_dict(data: dict[str, Any]) -> PolicyConfig:
    return _build(PolicyConfig, data, "").validate()


def load_policy_config(path: Path, method: str | None = None) -> PolicyConfig:
    """A config/policy/*.yaml; ``method`` overrides the file's method (same sizes for every variant)."""
    path = Path(path)
    if not path.is_file():
        raise PolicyConfigError(f"{path}: policy config not found")
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise PolicyConfigError(f"{path.name}: expected a mapping at the top level")
    if method is not None:
        data = {**data, "method": method}
    try:
        return config_from_dict(data)
    except PolicyConfigError as error:
        raise PolicyConfigError(f"{path.name}: {error}") from None
