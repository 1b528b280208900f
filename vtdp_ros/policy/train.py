"""`vtdp policy train`: one readable training loop (CleanRL-style) for every method.

out_dir gets: latest.safetensors (+ .json, + .resume.pt: optimizer, LR schedule, RNG states) every
``checkpoint_every_epochs`` and at the end or on Ctrl-C; history.json and loss_curve.png (train loss per
epoch, EMA validation loss); at the end policy.safetensors (EMA weights, fp32) and policy_fp16.safetensors.
Running the same command again resumes from latest.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vtdp_ros.policy.checkpoint import load_training_state, save_checkpoint
from vtdp_ros.policy.config import PolicyConfig
from vtdp_ros.policy.dataset import (
    STATE_MIN_SPAN,
    SequenceSampler,
    episode_seeds,
    gripper_targets_from_deltas,
    load_replay,
    robot_limits,
    split_episodes,
)
from vtdp_ros.policy.policy import EMA, DiffusionPolicy, make_policy, parameter_count


def to_torch(batch: dict[str, np.ndarray], device: str) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(np.ascontiguousarray(v)).to(device) for k, v in batch.items()}


def make_samplers(config: PolicyConfig, data: Path) -> tuple[SequenceSampler, SequenceSampler | None, Any]:
    keys = [*config.obs_keys, "action"]
    replay = load_replay(data, keys)
    if config.gripper_action == "target":  # the stores keep the executed deltas (data/action is the contract)
        replay.data["action"] = gripper_targets_from_deltas(replay.data["action"], replay.episode_ends,
                                                            robot_limits()["initial_target_m"])
    train_eps, val_eps = split_episodes(replay.n_episodes, config.train.val_ratio, config.train.seed)
    pads = {"horizon": config.horizon, "pad_before": config.n_obs_steps - 1, "pad_after": config.n_action_steps - 1,
            "keys": keys}
    train = SequenceSampler(replay, train_eps, **pads)
    val = SequenceSampler(replay, val_eps, **pads) if len(val_eps) else None
    return train, val, replay


@torch.no_grad()
def validation_loss(policy: DiffusionPolicy, sampler: SequenceSampler, batch_size: int, device: str,
                    seed: int = 0) -> float:
    """Mean noise-prediction loss over every validation window, fixed noise (comparable across epochs)."""
    generator = torch.Generator(device=device).manual_seed(seed)
    was_training = policy.training
    policy.eval()
    total, count = 0.0, 0
    for start in range(0, len(sampler), batch_size):
        windows = np.arange(start, min(start + batch_size, len(sampler)))
        loss = policy.compute_loss(to_torch(sampler.batch(windows), device), generator)
        total += float(loss) * len(windows)
        count += len(windows)
    policy.train(was_training)
    return total / max(count, 1)


def plot_history(history: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    epochs = [h["epoch"] for h in history]
    ax.plot(epochs, [h["train_loss"] for h in history], label="train (noise MSE)")
    val = [(h["epoch"], h["val_loss"]) for h in history if h.get("val_loss") is not None]
    if val:
        ax.plot(*zip(*val, strict=True), "o-", label="validation (EMA)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.set_yscale("log")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def train(config: PolicyConfig, data: Path, out_dir: Path, device: str = "cpu", epochs: int | None = None,
          progress: bool = True, log: Any = print) -> dict[str, Any]:
    """Train (or resume) a policy; returns the run's summary figures."""
    from tqdm import tqdm

    run = config.train
    epochs = epochs or run.epochs
    torch.set_num_threads(run.num_threads)
    torch.manual_seed(run.seed)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    train_sampler, val_sampler, replay = make_samplers(config, data)
    shapes = {k: list(v.shape[1:]) for k, v in replay.data.items()}
    # the scene seeds of the demos, in the checkpoint's info: an evaluation refuses to reuse them
    demo_seeds = sorted(set(episode_seeds(data)))
    size = config.encoder.image_size
    if "img" in shapes and shapes["img"][:2] != [size, size]:
        raise ValueError(f"{data}: data/img is {shapes['img'][0]}x{shapes['img'][1]}, the config's "
                         f"encoder.image_size is {size} (record with recording.policy_rgb_size_px: {size})")
    latest = out_dir / "latest.safetensors"
    resume_path = latest.with_suffix(".resume.pt")
    steps_per_epoch = math.ceil(len(train_sampler) / run.batch_size)
    if run.max_steps_per_epoch:
        steps_per_epoch = min(steps_per_epoch, run.max_steps_per_epoch)
    total_steps = epochs * steps_per_epoch

    if latest.is_file() and resume_path.is_file():
        policy, ema_model, info = load_training_state(latest)

        def comparable(c: PolicyConfig) -> dict[str, Any]:  # more epochs may continue a finished run
            d = c.to_dict()
            d["train"].pop("epochs")
            return d

        if comparable(policy.config) != comparable(config):
            raise ValueError(f"{latest}: its config differs from the requested one; use a new --out to start over")
        policy.to(device)
        ema = EMA(policy, run.ema_decay)
        ema.model.load_state_dict(ema_model.state_dict())
        state = torch.load(resume_path, weights_only=False)
        ema.steps, start_epoch, global_step = state["ema_steps"], info["epoch"], info["global_step"]
        history = state["history"]
        state_min_span = info.get("normalizer_state_min_span")  # a run started before the floors has none
        log(f"resuming {latest} at epoch {start_epoch} (step {global_step})")
    else:
        policy = make_policy(config, shapes).to(device)
        train_rows = np.concatenate([train_sampler.indices(w) for w in range(len(train_sampler))])
        rows = np.unique(train_rows)
        policy.fit_normalizer({k: replay.data[k][rows] for k in {*policy.normalizer.keys, "state"}},
                              {"state": STATE_MIN_SPAN})
        state_min_span = STATE_MIN_SPAN.tolist()
        ema = EMA(policy, run.ema_decay)
        state, start_epoch, global_step, history = None, 0, 0, []
    optimizer = torch.optim.AdamW(policy.parameters(), lr=run.lr, weight_decay=run.weight_decay)

    def lr_factor(step: int) -> float:  # linear warm-up, cosine decay to 0 (diffusion_policy's schedule)
        if step < run.warmup_steps:
            return (step + 1) / run.warmup_steps
        progress = (step - run.warmup_steps) / max(1, total_steps - run.warmup_steps)
        return 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))

    schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, lr_factor)
    rng = np.random.default_rng(run.seed)
    generator = torch.Generator(device=device).manual_seed(run.seed)
    if state is not None:
        optimizer.load_state_dict(state["optimizer"])
        schedule.load_state_dict(state["schedule"])
        rng.bit_generator.state = state["numpy_rng"]
        generator.set_state(state["torch_rng"])

    def run_info(epoch: int) -> dict[str, Any]:
        return {"epoch": epoch, "global_step": global_step, "data": str(data), "method": config.method,
                "demo_seeds": demo_seeds, "normalizer_state_min_span": state_min_span}

    def checkpoint(epoch: int) -> None:
        save_checkpoint(latest, policy, ema.model, run_info(epoch))
        torch.save({"optimizer": optimizer.state_dict(), "schedule": schedule.state_dict(), "ema_steps": ema.steps,
                    "numpy_rng": rng.bit_generator.state, "torch_rng": generator.get_state(), "history": history},
                   resume_path)
        (out_dir / "history.json").write_text(json.dumps(history, indent=1) + "\n")
        if history:
            plot_history(history, out_dir / "loss_curve.png", f"{config.method} on {Path(data).name}")

    log(f"{config.method}: {parameter_count(policy):,} parameters, {len(train_sampler)} train windows "
        f"({len(val_sampler) if val_sampler else 0} val), {steps_per_epoch} steps/epoch, device {device}")
    started, samples = time.perf_counter(), 0
    epoch = start_epoch
    try:
        for epoch in range(start_epoch, epochs):
            policy.train()
            order = rng.permutation(len(train_sampler))
            losses = []
            bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch + 1}/{epochs}", disable=not progress, leave=False)
            for i in bar:
                windows = order[i * run.batch_size:(i + 1) * run.batch_size]
                loss = policy.compute_loss(to_torch(train_sampler.batch(windows), device), generator)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                schedule.step()
                ema.update(policy)
                global_step += 1
                samples += len(windows)
                losses.append(float(loss.detach()))
                bar.set_postfix(loss=f"{losses[-1]:.4f}", lr=f"{schedule.get_last_lr()[0]:.1e}")
            record = {"epoch": epoch + 1, "train_loss": float(np.mean(losses)), "global_step": global_step,
                      "val_loss": None, "seconds": round(time.perf_counter() - started, 1)}
            if val_sampler is not None and ((epoch + 1) % run.val_every_epochs == 0 or epoch + 1 == epochs):
                record["val_loss"] = validation_loss(ema.model, val_sampler, run.batch_size, device)
            history.append(record)
            log(json.dumps(record))
            if (epoch + 1) % run.checkpoint_every_epochs == 0 or epoch + 1 == epochs:
                checkpoint(epoch + 1)
    except KeyboardInterrupt:
        log(f"interrupted in epoch {epoch + 1}: checkpoint of the finished epochs in {latest}")
        checkpoint(len(history) and history[-1]["epoch"])
        raise
    elapsed = time.perf_counter() - started
    info = run_info(epochs)
    save_checkpoint(out_dir / "policy.safetensors", policy, ema.model, info, weights="ema")
    save_checkpoint(out_dir / "policy_fp16.safetensors", policy, ema.model, info, fp16=True, weights="ema")
    summary = {"method": config.method, "params": parameter_count(policy), "epochs": epochs,
               "global_step": global_step, "final_train_loss": history[-1]["train_loss"] if history else None,
               "final_val_loss": next((h["val_loss"] for h in reversed(history) if h["val_loss"] is not None), None),
               "samples_per_s": round(samples / elapsed, 1) if samples else None, "seconds": round(elapsed, 1),
               "out": str(out_dir)}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary
