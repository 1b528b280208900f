"""Skills v2 item 6: a short SAC smoke (300 steps, replay buffer seeded with one scripted-solver episode) on
each new env: open_lid as configured, and Grasp / Rotate / Move with their opt-in family keys switched on in
a copy of config/ (VTDP_CONFIG_DIR), as the lead will switch them on in config/skill_training.yaml. Never a
real training: these only show that the envs, solvers and evaluation run end to end through train_skill."""

import json
from pathlib import Path

import pytest
from skill_configs import config_copy_with

from vtdp_ros.skills.evaluate import evaluate_skill
from vtdp_ros.skills.train import train_skill

# 300 SAC steps + 1 demo + 2 eval episodes take ~1 min alone; on the shared 2-core machine up to 5x that
pytestmark = pytest.mark.timeout(900)
SMOKE = {"learning_starts": 100, "batch_size": 32}
OPT_IN = {
    "grasp": ({"family_weight_block": 1.0, "family_weight_knob": 1.0, "family_weight_handle": 1.0,
               "family_weight_cup": 1.0, "family_experts": []}, {}),   # all four in one network
    "rotate": ({"family_weight_block": 1.0, "family_weight_cup": 1.0, "lift_before_start_m": 0.12},
               {"goal_angle_ranges_rad": [[-1.8, -0.6], [0.6, 1.8]]}),
    "move": ({"family_weight_block": 1.0, "family_weight_cup": 1.0}, {}),
}


def smoke(skill: str, models: Path) -> dict:
    path = train_skill(skill, steps=300, models_dir=models, progress_bar=False, sac_overrides=SMOKE, demo_episodes=1,
                       pretrain_steps=20)
    config = json.loads((path.parent / "config.json").read_text())
    assert config["demos"]["demo_episodes"] == 1 and config["demos"]["demo_protective_stops"] == 0
    figures = evaluate_skill(skill, episodes=2, models_dir=models, progress_bar=False)
    assert figures["episodes"] == 2 and 0.0 <= figures["success_rate"] <= 1.0
    return {"config": config, "figures": figures}


def test_open_lid_trains_and_evaluates(tmp_path):
    result = smoke("open_lid", tmp_path / "models")
    assert result["config"]["demos"]["demo_successes"] == 1
    assert result["figures"]["action_dims"] == 4 and set(result["figures"]["success_by_family"]) == {"knob"}


@pytest.mark.parametrize("skill", sorted(OPT_IN))
def test_family_variants_train_and_report_success_by_family(skill, tmp_path, monkeypatch):
    extra, randomization = OPT_IN[skill]
    config_copy_with(tmp_path, monkeypatch, skill, randomization, **extra)
    result = smoke(skill, tmp_path / "models")
    families = {key.removeprefix("family_weight_") for key in extra if key.startswith("family_weight_")}
    assert result["config"]["skill_config"]["extra"]["family_weight_block"] == 1.0
    assert set(result["figures"]["success_by_family"]) <= families
