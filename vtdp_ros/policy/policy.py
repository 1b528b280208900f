"""The diffusion policy: normalizer, per-modality encoders, transformer denoiser, DDPM/DDIM schedulers.

One class serves every method of the modality table (config.METHOD_OBS_KEYS picks the encoders); the
registry maps method names to it. ``predict_action`` is the fast path (observation encoded once, the
decoder's cross-attention K/V cached across the denoising steps, inference_mode); ``predict_action_reference``
is the eager baseline that re-encodes the observation at every denoising step.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import nn

from vtdp_ros.policy.config import METHOD_OBS_KEYS, PolicyConfig
from vtdp_ros.policy.denoiser import TransformerDenoiser
from vtdp_ros.policy.encoders import ImageEncoder, PointEncoder, StateEncoder

CLOUD_KEYS = ("point_cloud", "tactile_point_cloud")


class Normalizer(nn.Module):
    """Per-dimension min-max to [-1, 1] (clouds: per coordinate over all points); stats live in buffers so they
    travel inside the checkpoint.

    A dimension with (almost) no range (under MIN_SPAN) is scaled as if its range were MIN_SPAN, so that whatever
    the network outputs in [-1, 1] maps back to within MIN_SPAN of the constant. Centring it with scale 1 (this
    normalizer's first rule) passed the network's output through in raw units: with the scripted reference's demos,
    whose roll and pitch commands span 4e-7 rad, the policy commanded ~0.002 rad a step of roll and pitch and
    tipped the fingers into the table (30 protective stops in 30 OS episodes).

    That rule is for what the network outputs (``OUTPUT_KEYS``). An *input* dimension that hardly varies in the
    demos must not magnify a deviation the demos never showed: the pad torques about x and y (0 in every demo,
    scale 2e6) and the TCP's tilt entries of R (span 3e-4, scale 1e4) turned 0.5 mN m of torque noise or 0.01 rad
    of rotation noise into inputs of +-1000 and +-100, and every perturbed OS episode ended in a protective stop
    (`--perturb`, README "Robustness"). So ``fit`` takes a physical span floor per input dimension
    (``min_span``; the state's: vtdp_ros.policy.dataset.STATE_MIN_SPAN): a dimension spanning less is scaled as
    if it spanned the floor, centred on its demo range (a constant maps to 0), so a deviation of half the floor
    reaches the network as 1. An input dimension with no floor given that is constant gets scale 1 (its constant
    maps to -1; a deviation passes in raw units)."""

    MIN_SPAN = 1e-6
    OUTPUT_KEYS = ("action",)

    def __init__(self, dims: dict[str, int]) -> None:
        super().__init__()
        self.keys = sorted(dims)
        for key, dim in dims.items():
            self.register_buffer(f"{key}_scale", torch.ones(dim))
            self.register_buffer(f"{key}_offset", torch.zeros(dim))

    def fit(self, data: dict[str, np.ndarray], min_span: dict[str, np.ndarray] | None = None) -> None:
        """Stats from raw training arrays; ``min_span[key]``: per-dimension span floors (inputs only)."""
        min_span = min_span or {}
        for key in self.keys:
            array = np.asarray(data[key], np.float64)
            flat = array.reshape(-1, array.shape[-1])
            low, high = flat.min(0), flat.max(0)
            if key in min_span:
                if key in self.OUTPUT_KEYS:
                    raise ValueError(f"min_span: {key!r} is an output; its span floor is MIN_SPAN")
                floor = np.broadcast_to(np.asarray(min_span[key], np.float64), low.shape)
                if not np.all(np.isfinite(floor) & (floor > 0)):
                    raise ValueError(f"min_span[{key!r}] must be finite and > 0 for every dimension")
                middle, span = (low + high) / 2, np.maximum(high - low, floor)
                low = np.where(high - low < floor, middle - span / 2, low)
                scale = 2.0 / span
            else:
                scale = 2.0 / np.maximum(high - low, self.MIN_SPAN)
                if key not in self.OUTPUT_KEYS:
                    scale = np.where(high - low < self.MIN_SPAN, 1.0, scale)
            offset = -1.0 - low * scale
            getattr(self, f"{key}_scale").copy_(torch.as_tensor(scale, dtype=torch.float32))
            getattr(self, f"{key}_offset").copy_(torch.as_tensor(offset, dtype=torch.float32))

    def normalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        return x * getattr(self, f"{key}_scale") + getattr(self, f"{key}_offset")

    def unnormalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        return (x - getattr(self, f"{key}_offset")) / getattr(self, f"{key}_scale")


def make_schedulers(config: PolicyConfig) -> tuple[Any, Any]:
    from diffusers import DDIMScheduler, DDPMScheduler

    d = config.diffusion
    common = {"num_train_timesteps": d.num_train_timesteps, "beta_schedule": d.beta_schedule,
              "prediction_type": d.prediction_type, "clip_sample": d.clip_sample}
    return DDPMScheduler(**common), DDIMScheduler(**common, set_alpha_to_one=True, steps_offset=0)


class DiffusionPolicy(nn.Module):
    """p(action chunk | last n_obs_steps observations) by denoising diffusion."""

    def __init__(self, config: PolicyConfig, shapes: dict[str, list[int]]) -> None:
        super().__init__()
        config.validate()
        self.config, self.shapes = config, {k: list(v) for k, v in shapes.items()}
        for key in (*config.obs_keys, "action"):
            if key not in shapes:
                raise ValueError(f"shapes lacks {key!r} (method {config.method} reads {config.obs_keys})")
        e, t = config.encoder, config.transformer
        self.action_dim = int(shapes["action"][-1])
        encoders, dims = {}, {"action": self.action_dim}
        for key in config.obs_keys:
            if key == "point_cloud":
                encoders[key] = PointEncoder(shapes[key][-1], e.point_mlp, e.point_out)
            elif key == "tactile_point_cloud":
                encoders[key] = PointEncoder(shapes[key][-1], e.tactile_mlp, e.tactile_out)
            elif key == "state":
                encoders[key] = StateEncoder(shapes[key][-1], e.state_mlp, e.state_out)
            elif key == "img":
                encoders[key] = ImageEncoder(e.image_channels, e.image_out)
            if key != "img":
                dims[key] = int(shapes[key][-1])
        out_dims = {"point_cloud": e.point_out, "tactile_point_cloud": e.tactile_out, "state": e.state_out,
                    "img": e.image_out}
        self.encoders = nn.ModuleDict(encoders)
        self.to_token = nn.ModuleDict({k: nn.Linear(out_dims[k], t.n_emb) for k in config.obs_keys})
        self.normalizer = Normalizer(dims)
        self.denoiser = TransformerDenoiser(
            self.action_dim, config.horizon, config.n_obs_steps * len(config.obs_keys), t.n_emb, t.n_heads,
            t.n_cond_layers, t.n_layers, t.ffn_mult, t.dropout)
        self.train_scheduler, self.infer_scheduler = make_schedulers(config)

    # ---- observation -------------------------------------------------------------------------------
    def cond_tokens(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """(B, n_obs, ...) per key, raw units -> (B, n_obs * n_modalities, n_emb)."""
        n_obs = self.config.n_obs_steps
        tokens = []
        for key in self.config.obs_keys:
            x = obs[key]
            if x.shape[1] != n_obs:
                raise ValueError(f"obs[{key!r}] has {x.shape[1]} steps, the policy takes n_obs_steps={n_obs}")
            if key in CLOUD_KEYS:
                x = self.cloud_in_frame(x, obs["state"])
            batch = x.shape[0]
            x = x.reshape(batch * n_obs, *x.shape[2:])
            if key == "img":
                x = x.float().permute(0, 3, 1, 2) / 127.5 - 1.0
            else:
                x = self.normalizer.normalize(key, x.float())
            tokens.append(self.to_token[key](self.encoders[key](x)).reshape(batch, n_obs, -1))
        return torch.cat(tokens, dim=1)

    def cloud_in_frame(self, cloud: torch.Tensor | np.ndarray, state: torch.Tensor | np.ndarray) -> Any:
        """A (..., N, 3) cloud in the encoders' frame (config.encoder.cloud_frame); ``state`` (..., D) of the same
        steps. Used by the encoders and by the normalizer's fit, so both see the same numbers."""
        if self.config.encoder.cloud_frame == "base":
            return cloud
        return cloud - state[..., None, :3]

    def fit_normalizer(self, data: dict[str, np.ndarray], min_span: dict[str, np.ndarray] | None = None) -> None:
        """Fit the normalizer on raw training arrays (clouds taken into the encoders' frame first); ``min_span``:
        span floors per input key (Normalizer.fit)."""
        arrays = {k: data[k] for k in self.normalizer.keys}
        for key in CLOUD_KEYS:
            if key in arrays:
                arrays[key] = self.cloud_in_frame(np.asarray(arrays[key], np.float64), np.asarray(data["state"]))
        self.normalizer.fit(arrays, {k: v for k, v in (min_span or {}).items() if k in self.normalizer.keys})

    # ---- training ----------------------------------------------------------------------------------
    def compute_loss(self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None) -> torch.Tensor:
        """Noise-prediction MSE on a batch of windows {key: (B, horizon, ...)}."""
        obs = {k: batch[k][:, : self.config.n_obs_steps] for k in self.config.obs_keys}
        action = self.normalizer.normalize("action", batch["action"].float())
        noise = torch.randn(action.shape, generator=generator, device=action.device)
        steps = torch.randint(0, self.config.diffusion.num_train_timesteps, (action.shape[0],),
                              generator=generator, device=action.device)
        noisy = self.train_scheduler.add_noise(action, noise, steps)
        prediction = self.denoiser(noisy, steps, self.cond_tokens(obs))
        target = noise if self.config.diffusion.prediction_type == "epsilon" else action
        return torch.nn.functional.mse_loss(prediction, target)

    # ---- inference ---------------------------------------------------------------------------------
    def _sample(self, obs: dict[str, torch.Tensor], step_fn: Callable[[torch.Tensor, int], torch.Tensor],
                generator: torch.Generator | None) -> dict[str, torch.Tensor]:
        batch = next(iter(obs.values())).shape[0]
        device = next(self.parameters()).device
        x = torch.randn((batch, self.config.horizon, self.action_dim), generator=generator, device=device)
        scheduler = self.infer_scheduler
        for i, t in enumerate(self.inference_timesteps()):
            x = scheduler.step(step_fn(x, i), t, x).prev_sample
        action = self.normalizer.unnormalize("action", x)
        start = self.config.n_obs_steps - 1
        return {"action_pred": action, "chunk": action[:, start:start + self.config.n_pred_actions],
                "action": action[:, start:start + self.config.n_action_steps]}

    def inference_timesteps(self) -> torch.Tensor:
        self.infer_scheduler.set_timesteps(self.config.diffusion.num_inference_steps)
        return self.infer_scheduler.timesteps

    def predict_action(self, obs: dict[str, torch.Tensor],
                       generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Fast path: encode the observation once, cache the memory's K/V and the step embeddings, then run only
        the decoder at each DDIM step."""
        with torch.inference_mode():
            kv = self.denoiser.memory(self.cond_tokens(obs))
            device = next(self.parameters()).device
            times = self.denoiser.time_embedding(self.inference_timesteps().to(device))
            return self._sample(obs, lambda x, i: self.denoiser.denoise(x, None, kv, times[i:i + 1]), generator)

    def predict_action_reference(self, obs: dict[str, torch.Tensor],
                                 generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Eager baseline: the whole network, observation encoders included, at every denoising step."""
        timesteps = self.inference_timesteps()
        device = next(self.parameters()).device

        def step(x: torch.Tensor, i: int) -> torch.Tensor:
            t = timesteps[i].reshape(1).to(device).expand(x.shape[0])
            return self.denoiser(x, t, self.cond_tokens(obs))

        with torch.no_grad():
            return self._sample(obs, step, generator)


POLICY_REGISTRY: dict[str, type[DiffusionPolicy]] = {method: DiffusionPolicy for method in METHOD_OBS_KEYS}
# oracle_demos is VT-DP trained on demos of the privileged scripted reference: a data source, not a model.
DATA_SOURCE_METHODS = {"oracle_demos": "vtdp"}


def model_method(method: str) -> str:
    """The model a method name trains ("oracle_demos" -> "vtdp")."""
    method = DATA_SOURCE_METHODS.get(method, method)
    if method not in POLICY_REGISTRY:
        known = sorted(POLICY_REGISTRY) + sorted(DATA_SOURCE_METHODS)
        raise ValueError(f"unknown policy method {method!r}; known: {known}")
    return method


def make_policy(config: PolicyConfig, shapes: dict[str, list[int]]) -> DiffusionPolicy:
    return POLICY_REGISTRY[model_method(config.method)](config, shapes)


def parameter_count(module: nn.Module) -> int:
    return int(sum(p.numel() for p in module.parameters()))


def parameter_breakdown(policy: DiffusionPolicy) -> dict[str, int]:
    d = policy.denoiser
    return {"obs_encoders": parameter_count(policy.encoders) + parameter_count(policy.to_token),
            "cond_encoder": parameter_count(d.cond_encoder) + parameter_count(d.cond_norm) + d.cond_pos.numel(),
            "decoder": parameter_count(d) - parameter_count(d.cond_encoder) - parameter_count(d.cond_norm)
            - d.cond_pos.numel(), "total": parameter_count(policy)}


class EMA:
    """Exponential moving average of a policy's weights, warmed up as in diffusion_policy (decay grows with
    the step count up to ``max_decay``)."""

    def __init__(self, policy: DiffusionPolicy, max_decay: float) -> None:
        self.model = copy.deepcopy(policy).eval().requires_grad_(False)
        self.max_decay, self.steps = max_decay, 0

    def decay(self) -> float:
        return min(self.max_decay, (1 + self.steps) / (10 + self.steps))

    @torch.no_grad()
    def update(self, policy: DiffusionPolicy) -> None:
        decay = self.decay()
        for ema_p, p in zip(self.model.parameters(), policy.parameters(), strict=True):
            ema_p.mul_(decay).add_(p.detach(), alpha=1.0 - decay)
        for ema_b, b in zip(self.model.buffers(), policy.buffers(), strict=True):
            ema_b.copy_(b)
        self.steps += 1
