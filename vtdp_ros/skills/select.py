"""Checkpoint selection on validation seeds (early stopping for a SAC skill).

SAC on a long skill can peak and fall back (Horizontal pull, 2026-12-21: 0.55 validation success at 10k steps,
0.00 at 15k, 0.35 at 20k, 0.15 at 30k). ``select_checkpoint`` evaluates every periodic checkpoint of a run and
its final policy on validation seeds, keeps the best as ``policy.zip`` (the final one stays as
``policy_final.zip``) and writes every candidate's figures to ``selection.json``. The validation seeds must not
overlap the seeds of the committed evaluation (``vtdp skills eval``: seed 0, 100 episodes), so the reported
success stays a held-out figure. A later ``vtdp skills train`` resumes from the selected policy.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

from vtdp_ros.skills.checkpoints import CheckpointError, run_dir
from vtdp_ros.skills.evaluate import evaluate_skill

CHECKPOINT_NAME = re.compile(r"step_(\d+)_steps\.zip$")
EVAL_EPISODES = 100   # the committed evaluation: seed 0, episodes 0..99 (evaluate.EVAL_SEED_OFFSET + i)


class SelectionError(ValueError):
    pass


def validation_overlaps_eval(seed: int, episodes: int, eval_seed: int = 0, eval_episodes: int = EVAL_EPISODES) -> bool:
    """Whether evaluation seeds ``seed`` x ``episodes`` share an episode with the committed evaluation's."""
    first, last = seed * episodes, (seed + 1) * episodes
    eval_first, eval_last = eval_seed * eval_episodes, (eval_seed + 1) * eval_episodes
    return first < eval_last and eval_first < last


def _candidates(out: Path) -> list[tuple[int, Path]]:
    found = []
    for path in sorted((out / "checkpoints").glob("step_*_steps.zip")):
        match = CHECKPOINT_NAME.search(path.name)
        if match:
            found.append((int(match.group(1)), path))
    final = out / "policy_final.zip" if (out / "policy_final.zip").exists() else out / "policy.zip"
    if final.exists():
        steps = _timesteps(final)
        if steps not in {s for s, _ in found}:
            found.append((steps, final))
    return sorted(found)


def _timesteps(path: Path) -> int:
    """num_timesteps of a saved SB3 model, read from its zip's data (no policy construction)."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError) as error:
        raise CheckpointError(f"checkpoint {path} is corrupt: {error}") from error
    return int(data["num_timesteps"])


def select_checkpoint(skill: str, force_penalty: bool = True, models_dir: Path | None = None, episodes: int = 20,
                      seed: int = 50, progress_bar: bool = True, family: str | None = None) -> dict:
    if validation_overlaps_eval(seed, episodes):
        raise SelectionError(f"validation seeds (seed {seed}, {episodes} episodes) overlap the committed evaluation's "
                             f"(seed 0, {EVAL_EPISODES} episodes); choose seed >= {-(-EVAL_EPISODES // episodes)}")
    out = run_dir(skill, force_penalty, models_dir, family)
    candidates = _candidates(out)
    if not candidates:
        raise SelectionError(f"no checkpoints in {out} (train with `vtdp skills train --skill {skill}` first)")
    figures = []
    for steps, path in candidates:
        result = evaluate_skill(skill, force_penalty, episodes=episodes, models_dir=models_dir, checkpoint=path,
                                seed=seed, progress_bar=progress_bar, family=family)
        figures.append({"steps": steps, "checkpoint": path.name, "success_rate": result["success_rate"],
                        "protective_stops": result["protective_stops"],
                        "mean_hand_force_n": result["mean_hand_force_n"],
                        "mean_contact_force_n": result["mean_contact_force_n"]})
    # best validation success; ties: fewer stops, then the gentler hand
    best = max(figures, key=lambda f: (f["success_rate"], -f["protective_stops"], -f["mean_hand_force_n"]))
    chosen = dict(candidates)[best["steps"]]
    if not (out / "policy_final.zip").exists() and (out / "policy.zip").exists():
        shutil.copyfile(out / "policy.zip", out / "policy_final.zip")
    if chosen.resolve() != (out / "policy.zip").resolve():
        shutil.copyfile(chosen, out / "policy.zip")
    selection = {"skill": skill, "force_penalty": force_penalty, "family_expert": family, "validation_seed": seed,
                 "validation_episodes": episodes, "selected_steps": best["steps"], "candidates": figures}
    (out / "selection.json").write_text(json.dumps(selection, indent=2))
    config_path = out / "config.json"
    if config_path.exists():
        config = json.loads(config_path.read_text())
        config["selected_checkpoint_steps"] = best["steps"]
        config_path.write_text(json.dumps(config, indent=2))
    return selection
