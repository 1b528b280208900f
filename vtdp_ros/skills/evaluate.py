"""Seeded, randomized evaluation of a trained skill: success rate and contact-force statistics.

Contact force is measured as in the paper: on both pads, over contact periods only (a pad's normal
force enters the statistics at every step where that pad is in contact). The whole hand is measured
too (sim_bridge.contacts): "mean_hand_force_n" is the mean hand-object force (pads + fingers + gripper +
wrist vs the task object) over the control steps with any hand-object contact, "max_hand_force_n" its
largest physics-substep value; "protective_stops" counts the episodes ended by the protective stop.
Nothing is written unless ``save`` (the CLI's --save): evaluating must not overwrite the committed figures.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from sim_bridge.contacts import ForceStatistics
from sim_bridge.skill_envs import make_skill_env
from sim_bridge.skill_envs.base import family_experts
from vtdp_ros.skills.checkpoints import load_policy, run_dir, variant_name

EVAL_SEED_OFFSET = 1_000_000  # evaluation seeds never overlap the training resets


def episode_outcome(info: dict[str, Any], protective_stopped: bool) -> str:
    """How an episode ended: success, protective_stop, failed (the env's own failure: dropped, knocked away,
    slid out of the grip) or timeout (max_steps reached without either)."""
    if info.get("is_success"):
        return "success"
    if protective_stopped or info.get("protective_stop"):
        return "protective_stop"
    return "failed" if info.get("failed") else "timeout"


def evaluate_skill(skill: str, force_penalty: bool = True, episodes: int = 100, models_dir: Path | None = None,
                   checkpoint: Path | None = None, seed: int = 0, save: bool = False,
                   progress_bar: bool = True, reset_options: dict[str, Any] | None = None,
                   family: str | None = None) -> dict:
    """``reset_options``: passed to every ``env.reset`` (a fixed goal, family or start, e.g. Rotate at PB's pour
    angle); the figures then say so under "reset_options" and are never saved as the run's eval.json.

    What is evaluated: by default the skill as the library runs it (its base policy with its family experts, on
    every family it serves); with ``family`` that expert alone on its family; with ``checkpoint`` (and no
    ``family``) that file as the base policy, on the base policy's families."""
    if reset_options and save:
        raise ValueError("an evaluation with reset_options is not the run's eval.json: save must be False")
    model = load_policy(skill, force_penalty, models_dir, checkpoint, family=family)
    env = make_skill_env(skill, force_penalty=force_penalty, family=family,
                         library=checkpoint is None or family is not None)
    successes, lengths, forces = [], [], []
    hand = ForceStatistics()
    stops = 0
    by_family: dict[str, list[bool]] = {}
    outcomes: dict[str, int] = {}
    try:
        for episode in tqdm(range(episodes), desc=f"eval {skill}", unit="ep", disable=not progress_bar):
            observation, _ = env.reset(seed=EVAL_SEED_OFFSET + seed * episodes + episode,
                                       options=dict(reset_options) if reset_options else None)
            done, info = False, {}
            while not done:
                action, _ = model.predict(observation, deterministic=True)
                observation, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
            successes.append(bool(info.get("is_success", False)))
            by_family.setdefault(env.object_family, []).append(successes[-1])
            lengths.append(env.steps)
            forces.extend(env.episode_contact_forces_n)
            hand.extend(env.episode_force_stats)
            stops += int(env.protective_stopped)
            outcome = episode_outcome(info, env.protective_stopped)
            outcomes[outcome] = outcomes.get(outcome, 0) + 1
        action_axes = list(env.config.action_axes)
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
        "mean_hand_force_n": round(hand.mean_hand_force_n, 4),
        "max_hand_force_n": round(hand.max_hand_force_n, 4),
        "protective_stops": stops,
        "action_dims": len(action_axes),
        "action_axes": action_axes,
        "success_by_family": {family: round(float(np.mean(v)), 4) for family, v in sorted(by_family.items())},
        "outcomes": dict(sorted(outcomes.items())),
    }
    served_by_experts = family_experts(env.config.extra)
    if family is not None:
        figures["family_expert"] = family
    elif served_by_experts and checkpoint is None:
        figures["family_experts"] = served_by_experts
    if reset_options:
        figures["reset_options"] = dict(reset_options)
    if save and checkpoint is None:
        out = run_dir(skill, force_penalty, models_dir, family)
        (out / "eval.json").write_text(json.dumps(figures, indent=2))
        np.save(out / "eval_contact_forces_n.npy", force_array.astype(np.float32))
        np.save(out / "eval_hand_forces_n.npy", np.asarray(hand.contact_step_means_n, dtype=np.float32))
    return figures
