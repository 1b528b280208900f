"""Seeded, randomized evaluation of a trained skill: success rate and contact-force statistics.

Contact force is measured as in the paper: on both pads, over contact periods only (a pad's normal
force enters the statistics at every step where that pad is in contact).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sim_bridge.skill_envs import make_skill_env
from vtdp_ros.skills.checkpoints import load_policy, run_dir, variant_name

EVAL_SEED_OFFSET = 1_000_000  # evaluation seeds never overlap the training resets


def evaluate_skill(skill: str, force_penalty: bool = True, episodes: int = 100, models_dir: Path | None = None,
                   checkpoint: Path | None = None, seed: int = 0, save: bool = True,
                   progress_bar: bool = True) -> dict:
    model = load_policy(skill, force_penalty, models_dir, checkpoint)
    env = make_skill_env(skill, force_penalty=force_penalty)
    successes, lengths, forces = [], [], []
    try:
        for episode in tqdm(range(episodes), desc=f"eval {skill}", unit="ep", disable=not progress_bar):
            observation, _ = env.reset(seed=EVAL_SEED_OFFSET + seed * episodes + episode)
            done, info = False, {}
            while not done:
                action, _ = model.predict(observation, deterministic=True)
                observation, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
            successes.append(bool(info.get("is_success", False)))
            lengths.append(env.steps)
            forces.extend(env.episode_contact_forces_n)
    finally:
        env.close()
    force_array = np.asarray(forces, dtype=float)
    figures = {
        "skill": skill,
        "variant": variant_name(force_penalty),
        "episodes": episodes,
        "success_rate": round(float(np.mean(successes)), 4),
        "mean_contact_force_n": round(float(force_array.mean()), 4) if force_array.size else 0.0,
        "p95_contact_force_n": round(float(np.percentile(force_array, 95)), 4) if force_array.size else 0.0,
        "max_contact_force_n": round(float(force_array.max()), 4) if force_array.size else 0.0,
        "mean_episode_steps": round(float(np.mean(lengths)), 2),
    }
    if save and checkpoint is None:
        out = run_dir(skill, force_penalty, models_dir)
        (out / "eval.json").write_text(json.dumps(figures, indent=2))
        np.save(out / "eval_contact_forces_n.npy", force_array.astype(np.float32))
    return figures
