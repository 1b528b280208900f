"""`vtdp policy eval --perturb`: widened/shifted scene ranges, observation noise, the JSON's "perturbation",
`--save` (and nothing written without it), clear errors for bad settings."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from sim_bridge.validation import ConfigError
from tests.policy.test_model import SHAPES, TINY
from vtdp_ros.eval.closed_loop import evaluate
from vtdp_ros.eval.perturbation import (
    ObservationNoise,
    Perturbation,
    ScenePerturbation,
    SensorNoise,
    load_perturbation,
    perturbed_task_config,
)
from vtdp_ros.policy.checkpoint import save_checkpoint
from vtdp_ros.policy.dataset import STATE_DIM
from vtdp_ros.policy.policy import make_policy

torch.set_num_threads(1)
IDENTITY = Perturbation(ScenePerturbation(1.0, 0.0, 0.0, 0.0, 1.0), SensorNoise(0, 0, 0, 0, 0, 0, 0), "test")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    policy = make_policy(TINY, SHAPES)
    return save_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.safetensors", policy, policy)


def test_ranges_widen_about_the_centre_and_shift():
    config, train, changes = perturbed_task_config("OS", ScenePerturbation(1.5, 0.01, -0.02, 0.1, 1.5))
    assert changes["block.x_m"] == {"train": [0.38, 0.52], "eval": [0.355, 0.565]}  # 0.45 +- 0.105, +0.01
    assert changes["block.y_m"]["eval"] == pytest.approx([-0.25, -0.07])
    assert changes["block.size_scale"]["eval"] == pytest.approx([0.7875, 1.1625])  # no shift for sizes
    assert config.block.placement.yaw_rad.low == pytest.approx(-0.9 + 0.1)
    assert train["platform.x_m"].low == 0.40 and config.platform.placement.x_m.low == pytest.approx(0.38)
    _, _, pb = perturbed_task_config("PB", ScenePerturbation())
    assert "cup.yaw_rad" not in pb  # already a full turn


def test_identity_perturbation_gives_the_plain_eval(checkpoint):
    """Factor 1 and zero noise through the perturbed reset path == the plain eval, step for step."""
    plain = evaluate("OS", "vtdp", checkpoint, episodes=1, seed=500, max_steps=4, threads=1)
    same = evaluate("OS", "vtdp", checkpoint, episodes=1, seed=500, max_steps=4, threads=1, perturbation=IDENTITY)
    described = same.pop("perturbation")
    for key in ("inference_hz",):
        plain.pop(key), same.pop(key)
    assert same == plain
    assert described["episodes_out_of_range"] == 0 and described["out_of_range"] == [[]]


def test_perturbed_eval_json_names_what_changed(checkpoint):
    wide = Perturbation(ScenePerturbation(range_factor=1.0, shift_x_m=0.2), SensorNoise(), "test")
    figures = evaluate("OS", "vtdp", checkpoint, episodes=2, seed=500, max_steps=3, threads=1, perturbation=wide)
    described = figures["perturbation"]
    assert described["ranges"]["block.x_m"]["eval"] == pytest.approx([0.58, 0.72])
    # x shifted 20 cm past the training range: every episode's block and platform x lie outside it
    assert described["episodes_out_of_range"] == 2
    assert all({"block.x_m", "platform.x_m"} <= set(names) for names in described["out_of_range"])
    assert described["noise"]["point_cloud_std_m"] == 0.002 and figures["episodes"] == 2
    assert len(figures["episode_contact_forces_n"]) == 2


def test_observation_noise_is_seeded_and_keeps_the_rotation():
    rng = np.random.default_rng(0)
    obs = {"point_cloud": rng.uniform(0, 1, (256, 3)).astype(np.float32),
           "tactile_point_cloud": rng.uniform(0, 1, (128, 3)).astype(np.float32),
           "state": np.zeros(STATE_DIM, np.float32)}
    obs["state"][3:9] = [1, 0, 0, 0, -1, 0]  # R columns of a downward TCP
    a = ObservationNoise(SensorNoise(), 7)(obs)
    b = ObservationNoise(SensorNoise(), 7)(obs)
    c = ObservationNoise(SensorNoise(), 8)(obs)
    assert np.array_equal(a["point_cloud"], b["point_cloud"]) and not np.array_equal(a["state"], c["state"])
    jitter = a["point_cloud"] - obs["point_cloud"]
    assert 0.0015 < float(jitter.std()) < 0.0025 and a["point_cloud"].dtype == np.float32
    col0, col1 = a["state"][3:6], a["state"][6:9]
    assert abs(np.linalg.norm(col0) - 1) < 1e-5 and abs(float(col0 @ col1)) < 1e-5
    assert not np.allclose(col0, [1, 0, 0], atol=1e-6)
    unchanged = ObservationNoise(SensorNoise(0, 0, 0, 0, 0, 0, 0), 7)(obs)
    assert all(np.array_equal(unchanged[k], obs[k]) for k in obs)


def test_bad_settings_fail_naming_the_key(tmp_path):
    assert load_perturbation().scene.range_factor == 1.5  # the committed config/policy/perturb.yaml
    cases = {"scene: {range_factr: 2}\n": "scene.range_factr: unknown key",
             "noise: {tactile_std_m: -1}\n": "noise.tactile_std_m: expected a finite number >= 0",
             "scene: {size_factor: 0.5}\n": "scene.size_factor: expected a finite number >= 1",
             "noise: {pad_force_std_n: .nan}\n": "pad_force_std_n",
             "wind: {}\n": "wind: unknown key"}
    for text, message in cases.items():
        path = tmp_path / "p.yaml"
        path.write_text(text)
        with pytest.raises(ConfigError, match=message):
            load_perturbation(path)


def test_cli_save_writes_only_with_save(checkpoint, tmp_path, capsys):
    from vtdp_ros.cli import main

    results = tmp_path / "results"
    base = ["policy", "eval", "--task", "OS", "--method", "vtdp", "--checkpoint", str(checkpoint), "--episodes", "1",
            "--seed", "600", "--max-steps", "2", "--threads", "1", "--results-dir", str(results), "--json"]
    assert main(base + ["--perturb"]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert "perturbation" in printed and not results.exists()  # no --save: nothing written
    assert main(base + ["--perturb", "--save"]) == 0
    saved = json.loads((results / "OS" / "vtdp_perturbed.json").read_text())
    assert saved["perturbation"]["ranges"]["block.x_m"]["eval"] == [0.345, 0.555]
    assert saved["checkpoint"] == str(checkpoint) and not (results / "OS" / "vtdp.json").exists()
    capsys.readouterr()
    assert main(base + ["--perturb", "--via", "graph"]) == 2
    assert "--perturb runs in-process only" in capsys.readouterr().err
    assert main(base[:5] + ["bc"] + base[6:] + ["--save"]) == 2
    assert "unknown policy method 'bc'" in capsys.readouterr().err and not (results / "OS" / "bc.json").exists()
