"""`vtdp datagen --episodes 1 --loopback --json` end to end in a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_cli_one_episode(tmp_path):
    out = tmp_path / "os"
    proc = subprocess.run([sys.executable, "-m", "vtdp_ros.cli", "datagen", "--task", "OS", "--episodes", "1",
                           "--seed", "1", "--loopback", "--json", "--out", str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    figures = json.loads(proc.stdout.strip().splitlines()[-1])
    for key in ("task", "episodes", "recorded", "kept", "kept_rate", "rejected", "mean_contact_force_n_kept",
                "out", "seconds_per_episode"):
        assert key in figures, key
    assert figures["task"] == "OS" and figures["episodes"] == 1 and figures["recorded"] == 1
    assert figures["planner"]["loopback"] is True
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["episodes"]) == 1 and (out / manifest["episodes"][0]["bag"]).is_dir()
    assert "datagen OS" in proc.stderr  # tqdm progress bar


def test_cli_rejects_bad_episodes():
    proc = subprocess.run([sys.executable, "-m", "vtdp_ros.cli", "datagen", "--task", "OS", "--episodes", "0"],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "episodes" in proc.stderr


def test_cli_refuses_to_overwrite(tmp_path):
    (tmp_path / "rejected" / "OS_seed00000").mkdir(parents=True)
    proc = subprocess.run([sys.executable, "-m", "vtdp_ros.cli", "datagen", "--task", "OS", "--loopback",
                           "--out", str(tmp_path)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "exists already" in proc.stderr, proc.stderr[-1000:]
