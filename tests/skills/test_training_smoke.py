"""Each learned skill trains for a few hundred SAC steps, saves, reloads and evaluates; bad checkpoints fail clearly."""

import csv
import json

import pytest
import yaml

from sim_bridge.config import config_dir
from vtdp_ros.skills.checkpoints import CheckpointError, checkpoint_path, load_policy
from vtdp_ros.skills.evaluate import evaluate_skill
from vtdp_ros.skills.train import train_skill

SKILLS = ["grasp", "rotate", "move", "lateral_move", "horizontal_pull"]
EVAL_KEYS = {"skill", "variant", "episodes", "success_rate", "mean_contact_force_n", "p95_contact_force_n",
             "max_contact_force_n"}
NEW_EVAL_KEYS = {"mean_hand_force_n", "max_hand_force_n", "protective_stops", "action_dims", "success_by_family"}


def env_families(skill: str) -> dict | None:
    """The families the committed config trains the skill on (None: its single default family)."""
    from sim_bridge.skill_envs import families
    from sim_bridge.skill_envs.base import load_skill_config

    return families.family_weights(load_skill_config(skill).extra)


def train_family_experts(skill: str, models_dir, force_penalty: bool = True, steps: int = 150) -> list[str]:
    """The skill's family experts (skill_training.yaml family_experts) at smoke size: the library needs them."""
    from sim_bridge.skill_envs.base import family_experts, load_skill_config

    names = family_experts(load_skill_config(skill).extra)
    for family in names:
        train_skill(skill, steps=steps, force_penalty=force_penalty, models_dir=models_dir, progress_bar=False,
                    demo_episodes=1, pretrain_steps=20, family=family,
                    sac_overrides={"learning_starts": 100, "batch_size": 32})
    return names


def _configured_demo_episodes(skill: str) -> int:
    training = yaml.safe_load((config_dir() / "skill_training.yaml").read_text())
    return int(training["skills"][skill].get("demo_episodes", 0))


@pytest.mark.parametrize("skill", SKILLS)
def test_train_then_load_and_evaluate(skill, tmp_path):
    # where the config trains from solver demos: one demo and 20 pretraining steps (the recipe, at a smoke size)
    demos = 1 if _configured_demo_episodes(skill) else None
    path = train_skill(skill, steps=200, models_dir=tmp_path, progress_bar=False, demo_episodes=demos,
                       pretrain_steps=20, sac_overrides={"learning_starts": 100, "batch_size": 32})
    assert path == checkpoint_path(skill, True, tmp_path) and path.is_file()
    run = path.parent
    assert (run / "config.json").is_file() and (run / "progress.csv").is_file()
    assert json.loads((run / "config.json").read_text())["skill"] == skill
    assert load_policy(skill, True, tmp_path, experts=False).num_timesteps == 200
    # a row of the first run (a 200-step run may not have logged one of its own yet)
    (run / "progress.csv").write_text("time/total_timesteps,rollout/success_rate\n123,0.25\n")
    # Resume continues from the saved step count, and keeps the progress rows of the run before it.
    train_skill(skill, steps=260, models_dir=tmp_path, progress_bar=False, sac_overrides={"learning_starts": 100})
    assert load_policy(skill, True, tmp_path, experts=False).num_timesteps == 260
    with (run / "progress.csv").open() as file:
        rows = list(csv.DictReader(file))
    assert rows[0]["time/total_timesteps"] == "123" and rows[0]["rollout/success_rate"] == "0.25"
    assert not (run / "progress_earlier.csv").exists()   # kept only while a resumed run is going
    # a resume killed before it ended left its predecessors' rows in progress_earlier.csv: the next one keeps them
    (run / "progress_earlier.csv").write_text("time/total_timesteps\n50\n")
    (run / "progress.csv").write_text("time/total_timesteps\n123\n")
    train_skill(skill, steps=280, models_dir=tmp_path, progress_bar=False, sac_overrides={"learning_starts": 100})
    with (run / "progress.csv").open() as file:
        assert [row["time/total_timesteps"] for row in csv.DictReader(file)][:2] == ["50", "123"]
    experts = train_family_experts(skill, tmp_path)
    # Evaluating prints only; eval.json is written with save=True (`vtdp skills eval --save`).
    figures = evaluate_skill(skill, episodes=2, models_dir=tmp_path, progress_bar=False)
    assert set(figures) >= EVAL_KEYS | NEW_EVAL_KEYS and figures["episodes"] == 2
    assert 0.0 <= figures["success_rate"] <= 1.0 and figures["variant"] == "force_penalty"
    assert figures["action_dims"] == len(figures["action_axes"]) and 0 <= figures["protective_stops"] <= 2
    trained_families = set(env_families(skill) or {"handle" if skill == "horizontal_pull" else "block"})
    assert set(figures["success_by_family"]) <= trained_families and figures["success_by_family"]
    assert figures.get("family_experts", []) == experts
    assert not (run / "eval.json").exists()
    saved = evaluate_skill(skill, episodes=2, models_dir=tmp_path, progress_bar=False, save=True)
    assert json.loads((run / "eval.json").read_text()) == saved


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(CheckpointError, match="no checkpoint for skill 'grasp'.*vtdp skills train --skill grasp"):
        load_policy("grasp", True, tmp_path)


def test_corrupt_checkpoint_is_a_clear_error(tmp_path):
    path = checkpoint_path("move", False, tmp_path)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"this is not a zip archive")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_policy("move", False, tmp_path)


def test_report_writes_table_box_plots_and_curves(tmp_path):
    from vtdp_ros.skills.report import write_report

    models = tmp_path / "models"
    for force_penalty in (True, False):
        train_skill("grasp", steps=150, force_penalty=force_penalty, models_dir=models, progress_bar=False,
                    demo_episodes=1, pretrain_steps=20, sac_overrides={"learning_starts": 100, "batch_size": 32})
        train_family_experts("grasp", models, force_penalty)
        evaluate_skill("grasp", force_penalty=force_penalty, episodes=2, models_dir=models, progress_bar=False,
                       save=True)
    table, boxes, curves = write_report(tmp_path / "report", models_dir=models, episodes=2)
    text = table.read_text()
    # The report states each skill's action dims (grasp: 5 of the paper's 7-D command).
    assert "| grasp | force_penalty | 5 (ax, ay, az, arz, ac) | 2 |" in text
    assert "| grasp | no_force_penalty | 5 (ax, ay, az, arz, ac) | 2 |" in text
    assert boxes.stat().st_size > 10_000 and curves.stat().st_size > 10_000


def test_resume_without_the_replay_buffer_collects_and_refills_demos_first(tmp_path, capsys):
    """A committed checkpoint travels without replay_buffer.pkl: resuming it must not sample an empty buffer
    (SB3: 'high <= 0'); it collects learning_starts steps and refills the demo side from the solver."""
    train_skill("grasp", steps=120, models_dir=tmp_path, progress_bar=False, demo_episodes=1, pretrain_steps=10,
                sac_overrides={"learning_starts": 60, "batch_size": 32})
    run = checkpoint_path("grasp", True, tmp_path).parent
    (run / "replay_buffer.pkl").unlink()
    capsys.readouterr()
    train_skill("grasp", steps=200, models_dir=tmp_path, progress_bar=False, demo_episodes=1,
                sac_overrides={"learning_starts": 60, "batch_size": 32})
    printed = capsys.readouterr().out
    assert "0 transitions in the replay buffer; collecting 60 steps before training" in printed
    assert "demo buffer refilled with" in printed
    model = load_policy("grasp", True, tmp_path, experts=False)
    assert model.num_timesteps == 200 and model.learning_starts == 180  # 120 + 60: updates ran from step 180
