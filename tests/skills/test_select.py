"""`vtdp skills select`: every checkpoint of a run evaluated on validation seeds, the best kept as policy.zip, the
final one as policy_final.zip, every candidate in selection.json; validation seeds never overlap the committed
evaluation's."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from vtdp_ros.skills.checkpoints import load_policy, run_dir
from vtdp_ros.skills.select import SelectionError, select_checkpoint, validation_overlaps_eval
from vtdp_ros.skills.train import train_skill

REPO = Path(__file__).resolve().parents[2]


def test_validation_seeds_must_not_overlap_the_committed_evaluation():
    # the committed evaluation: seed 0 x 100 episodes (episodes 0..99); seed s x n covers s*n .. s*n + n - 1
    assert validation_overlaps_eval(0, 20) and validation_overlaps_eval(4, 20)
    assert not validation_overlaps_eval(5, 20) and not validation_overlaps_eval(50, 20)
    assert validation_overlaps_eval(1, 100) is False and validation_overlaps_eval(0, 1)
    with pytest.raises(SelectionError, match=r"overlap the committed evaluation.*choose seed >= 5"):
        select_checkpoint("move", episodes=20, seed=3)


def test_cli_refuses_overlapping_seeds_with_exit_2(tmp_path):
    result = subprocess.run([sys.executable, "-m", "vtdp_ros.cli", "skills", "select", "--skill", "move",
                             "--models-dir", str(tmp_path), "--seed", "0"], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 2 and "overlap the committed evaluation" in result.stderr, result.stderr


def test_best_checkpoint_becomes_the_policy(tmp_path, monkeypatch):
    import shutil

    config = tmp_path / "config"
    shutil.copytree(REPO / "config", config)
    training = yaml.safe_load((config / "skill_training.yaml").read_text())
    training["defaults"]["checkpoint_every_steps"] = 100
    (config / "skill_training.yaml").write_text(yaml.safe_dump(training))
    monkeypatch.setenv("VTDP_CONFIG_DIR", str(config))
    models = tmp_path / "models"
    train_skill("move", steps=200, models_dir=models, progress_bar=False, demo_episodes=0,
                sac_overrides={"learning_starts": 50, "batch_size": 32})
    out = run_dir("move", True, models)
    final_bytes = (out / "policy.zip").read_bytes()

    selection = select_checkpoint("move", models_dir=models, episodes=1, seed=500, progress_bar=False)

    steps = [c["steps"] for c in selection["candidates"]]
    assert steps == [100, 200]   # the final policy (200 steps) is the 200-step checkpoint: listed once
    best = max(selection["candidates"],
               key=lambda c: (c["success_rate"], -c["protective_stops"], -c["mean_hand_force_n"]))
    assert selection["selected_steps"] == best["steps"]
    assert load_policy("move", True, models).num_timesteps == best["steps"]
    assert (out / "policy_final.zip").read_bytes() == final_bytes
    assert json.loads((out / "selection.json").read_text()) == selection
    assert json.loads((out / "config.json").read_text())["selected_checkpoint_steps"] == best["steps"]
    # selecting again finds the same candidates (the final one is read from policy_final.zip)
    again = select_checkpoint("move", models_dir=models, episodes=1, seed=500, progress_bar=False)
    assert [c["steps"] for c in again["candidates"]] == steps and again["selected_steps"] == best["steps"]
