"""`vtdp pipeline`: datagen -> dataset -> train -> eval on a tiny setting (1 oracle demo, the tiny config's 1
short epoch, 1 three-step eval episode), resumable (a rerun skips every stage), and a stop that names its stage
(datagen without skill checkpoints: every episode fails to execute, then the rerun finds 0 kept demos)."""

from __future__ import annotations

import json
import os
import time

import torch

from vtdp_ros.cli import main

torch.set_num_threads(1)
TINY = ["--config", "config/policy/tiny_test.yaml", "--epochs", "1", "--eval-episodes", "1", "--eval-seed", "900",
        "--max-steps", "3", "--no-progress", "--json"]


def _last_json(text: str) -> dict:
    return json.loads(text.strip().splitlines()[-1])


def test_pipeline_oracle_tiny_then_resume(tmp_path, capsys):
    out = tmp_path / "pipe"
    argv = ["pipeline", "--task", "OS", "--demos", "oracle", "--episodes", "1", "--seed", "0", "--out", str(out), *TINY]
    assert main(argv) == 0
    first = _last_json(capsys.readouterr().out)
    assert [first["stages"][s]["status"] for s in ("datagen", "dataset", "train", "eval")] == ["ran"] * 4
    assert first["stages"]["datagen"]["kept"] == 1 and first["stages"]["dataset"]["episodes"] == 1
    assert first["method"] == "oracle_demos" and first["eval"]["episodes"] == 1
    for path in ("demos/manifest.json", "dataset.zarr", "train/policy.safetensors", "eval.json"):
        assert (out / path).exists(), path
    assert not (out / "dataset.zarr.partial").exists()
    saved = json.loads((out / "eval.json").read_text())
    assert saved["method"] == "oracle_demos" and saved["seeds"] == [900]
    stamp = (out / "eval.json").stat().st_mtime
    time.sleep(0.05)
    assert main(argv) == 0  # every output exists: nothing runs again
    second = _last_json(capsys.readouterr().out)
    assert all(second["stages"][s]["status"] == "skipped" for s in second["stages"])
    assert second["eval"] == first["eval"] and (out / "eval.json").stat().st_mtime == stamp


def test_pipeline_stops_naming_the_stage(tmp_path, capsys):
    empty = tmp_path / "no_skills"
    empty.mkdir()
    out = tmp_path / "pipe"
    argv = ["pipeline", "--task", "OS", "--episodes", "1", "--seed", "0", "--planner", "keyword", "--models-dir",
            str(empty), "--out", str(out), *TINY]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "vtdp pipeline: stopped at stage 'datagen': vtdp datagen exited with code 1" in err
    # the manifest lists the finished (failed) episode: the rerun goes on and stops where the demos are missing
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("vtdp pipeline: stopped at stage 'dataset': ") and "0 kept demos of 1" in err[-1]
    assert "execution_error x1" in err[-1] and "--demos oracle" in err[-1]
    assert not (out / "dataset.zarr").exists() and not (out / "train").exists()


def test_pipeline_refuses_eval_seeds_among_the_demo_seeds(tmp_path, capsys):
    argv = ["pipeline", "--task", "OS", "--demos", "oracle", "--episodes", "3", "--out", str(tmp_path / "p"),
            "--eval-seed", "60"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "overlap the demo seeds" in err[0] and not os.listdir(tmp_path)
