"""Policy checkpoints: one safetensors file (weights, EMA weights and normalizer stats; config + shapes in its
metadata) with the same metadata as JSON beside it (``<name>.json``). Optimizer state for resuming training
goes to a separate ``<name>.resume.pt`` (never needed for inference)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from vtdp_ros.policy.config import PolicyConfigError, config_from_dict
from vtdp_ros.policy.policy import DiffusionPolicy, make_policy

FORMAT = "vtdp_policy_v1"


class CheckpointError(ValueError):
    """A policy checkpoint is missing, corrupt, or does not match its config."""


def save_checkpoint(path: Path, policy: DiffusionPolicy, ema: DiffusionPolicy | None = None,
                    info: dict[str, Any] | None = None, fp16: bool = False, weights: str = "both") -> Path:
    """Write ``path`` (.safetensors) + ``path.with_suffix('.json')``. ``weights``: both | ema (inference only)."""
    from safetensors.torch import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors: dict[str, torch.Tensor] = {}
    sources = {"model": policy, "ema": ema} if weights == "both" else {"ema": ema or policy}
    for prefix, module in sources.items():
        if module is None:
            continue
        for name, tensor in module.state_dict().items():
            tensor = tensor.detach().cpu()
            # the normalizer's stats stay fp32: a (nearly) constant dimension's scale (2 / MIN_SPAN) overflows fp16
            half = fp16 and tensor.is_floating_point() and not name.startswith("normalizer.")
            tensors[f"{prefix}.{name}"] = (tensor.half() if half else tensor).contiguous().clone()
    meta = {"format": FORMAT, "config": policy.config.to_dict(), "shapes": policy.shapes, "fp16": fp16,
            "info": info or {}}
    save_file(tensors, str(path), metadata={"vtdp": json.dumps(meta)})
    path.with_suffix(".json").write_text(json.dumps(meta, indent=1) + "\n")
    return path


def read_checkpoint(path: Path) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """(metadata, tensors); CheckpointError on a missing, truncated or foreign file."""
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        with safe_open(str(path), framework="pt") as handle:
            raw = (handle.metadata() or {}).get("vtdp")
            tensors = {key: handle.get_tensor(key) for key in handle.keys()}
    except (SafetensorError, OSError, ValueError, RuntimeError) as error:
        raise CheckpointError(f"{path}: not a readable safetensors checkpoint ({error})") from None
    if raw is None:
        raise CheckpointError(f"{path}: no VT-DP metadata (not written by vtdp policy train)")
    meta = json.loads(raw)
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    return meta, tensors


INFERENCE_SETTINGS = ("temporal_ensemble",)  # config keys that change how a trained policy runs, not its weights


def write_inference_settings(source: Path, out: Path, **settings: Any) -> Path:
    """A copy of ``source`` with the config's inference settings changed: the same tensors, byte for byte, and the
    same metadata otherwise; the change is recorded under info.inference_settings_from."""
    from safetensors.torch import save_file

    unknown = sorted(set(settings) - set(INFERENCE_SETTINGS))
    if unknown:
        raise ValueError(f"not inference settings: {unknown}; known: {list(INFERENCE_SETTINGS)}")
    meta, tensors = read_checkpoint(source)
    try:
        config_from_dict({**meta["config"], **settings})  # validated before anything is written
    except PolicyConfigError as error:
        raise CheckpointError(f"{source}: {error}") from None
    meta = {**meta, "config": {**meta["config"], **settings},
            "info": {**meta.get("info", {}), "inference_settings_from": str(source)}}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(out), metadata={"vtdp": json.dumps(meta)})
    out.with_suffix(".json").write_text(json.dumps(meta, indent=1) + "\n")
    return out


def load_policy(path: Path, weights: str = "ema", device: str = "cpu") -> DiffusionPolicy:
    """A policy in eval mode from a checkpoint (EMA weights by default; fp16 files are cast to fp32)."""
    meta, tensors = read_checkpoint(path)
    try:
        config = config_from_dict(meta["config"])
    except PolicyConfigError as error:
        raise CheckpointError(f"{path}: bad config in metadata: {error}") from None
    policy = make_policy(config, meta["shapes"])
    prefix = weights if any(k.startswith(f"{weights}.") for k in tensors) else "model"
    state = {k[len(prefix) + 1:]: v.float() if v.is_floating_point() else v
             for k, v in tensors.items() if k.startswith(f"{prefix}.")}
    if not state:
        raise CheckpointError(f"{path}: holds no {weights!r} or 'model' weights")
    try:
        policy.load_state_dict(state, strict=True)
    except RuntimeError as error:
        raise CheckpointError(f"{path}: weights do not match the config: {str(error)[:300]}") from None
    return policy.to(device).eval()


def load_training_state(path: Path) -> tuple[DiffusionPolicy, DiffusionPolicy, dict[str, Any]]:
    """(model, ema model, info) of a training checkpoint written with weights='both'."""
    meta, _ = read_checkpoint(path)
    return load_policy(path, "model").train(), load_policy(path, "ema"), meta["info"]
