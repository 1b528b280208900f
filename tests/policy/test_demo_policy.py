"""`run_policy_demo`: the committed VT-DP OS checkpoint drives one (shortened) episode through the sim graph;
the summary matches the in-process fast path on the same seed, and the picture and JSON are written."""

from __future__ import annotations

import json

import pytest
import torch

from vtdp_ros.eval.closed_loop import evaluate_seeds
from vtdp_ros.eval.demo_policy import PICTURE, SUMMARY, default_checkpoint, run_policy_demo
from vtdp_ros.policy.checkpoint import CheckpointError

torch.set_num_threads(1)


def test_policy_demo_in_the_graph(tmp_path):
    summary = run_policy_demo(tmp_path / "demo", seed=1000, max_steps=12)
    assert default_checkpoint().is_file() and summary["checkpoint"] == str(default_checkpoint())
    assert summary["via"] == "graph" and summary["task"] == "OS" and 1 <= summary["steps"] <= 12
    assert json.loads((tmp_path / "demo" / SUMMARY).read_text()) == summary
    assert (tmp_path / "demo" / PICTURE).stat().st_size > 20_000 and summary["inference_hz"] > 0
    assert set(summary["subgoals"]) and summary["dropped_commands"] >= 0
    fast = evaluate_seeds("OS", "vtdp", default_checkpoint(), [1000], 12, threads=1)[0]  # same seed and policy
    assert (summary["steps"], summary["success"], summary["protective_stop"]) == (
        fast["steps"], fast["success"], fast["protective_stop"] is not None)
    assert summary["max_hand_force_n"] == round(fast["max_hand_force_n"], 4)


def test_policy_demo_refuses_a_bad_checkpoint_before_starting(tmp_path):
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x00" * 64)
    with pytest.raises(CheckpointError):
        run_policy_demo(tmp_path / "demo", checkpoint=bad)
    assert not (tmp_path / "demo" / SUMMARY).exists()
