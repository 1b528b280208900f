"""`vtdp skills eval --reset-option KEY=VALUE`: every episode at a fixed goal (a task's pour angle), said in the
JSON, never saved as the run's eval.json; a malformed option is a usage error naming it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from vtdp_ros.skills.evaluate import episode_outcome, evaluate_skill

REPO = Path(__file__).resolve().parents[2]


def test_rotate_at_the_pour_angle_with_the_committed_policy():
    options = {"angle_rad": -1.8, "object_family": "cup", "start_tilt_rad": 0.0}
    figures = evaluate_skill("rotate", episodes=2, progress_bar=False, reset_options=options)
    assert figures["reset_options"] == options and figures["episodes"] == 2
    assert figures["success_by_family"].keys() == {"cup"}  # every episode drew the forced family
    # how each episode ended, counted: every episode once, successes as the success rate says
    assert sum(figures["outcomes"].values()) == 2
    assert figures["outcomes"].get("success", 0) == round(figures["success_rate"] * 2)
    with pytest.raises(ValueError, match="not the run's eval.json"):
        evaluate_skill("rotate", episodes=1, progress_bar=False, reset_options=options, save=True)


@pytest.mark.parametrize("option, message", [("angle_rad", "expected KEY=VALUE"), ("angle_rad=nan", "finite"),
                                             ("1x=2", "expected KEY=VALUE")])
def test_a_malformed_reset_option_is_a_usage_error(option, message):
    done = subprocess.run([sys.executable, "-m", "vtdp_ros.cli", "skills", "eval", "--skill", "rotate", "--episodes",
                           "1", "--reset-option", option], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and message in done.stderr, done.stderr[-1000:]


def test_reset_options_and_save_are_refused_together():
    done = subprocess.run([sys.executable, "-m", "vtdp_ros.cli", "skills", "eval", "--skill", "rotate", "--episodes",
                           "1", "--reset-option", "angle_rad=-1.8", "--save", "--json"], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "drop --save" in done.stderr, done.stderr[-1000:]
    assert json.loads((REPO / "models/skills/rotate/force_penalty/eval.json").read_text())["episodes"] == 100


def test_episode_outcome_names_how_an_episode_ended():
    assert episode_outcome({"is_success": True}, False) == "success"
    assert episode_outcome({"is_success": False, "failed": True, "protective_stop": True}, True) == "protective_stop"
    assert episode_outcome({"is_success": False, "failed": True}, False) == "failed"
    assert episode_outcome({"is_success": False, "failed": False}, False) == "timeout"
