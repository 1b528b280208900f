"""`vtdp demo` (what `make demo` runs): plans offline, executes with the skills, records one bag that reads back,
and writes a summary + picture whatever the task's outcome (a failed task is reported, never a crash)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from msgs_py import topics as T

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.timeout(900)  # ~50 s idle; several minutes on the shared 2-core machine under training load
def test_demo_plans_executes_records_and_reports(tmp_path):
    out = tmp_path / "demo_out"
    proc = subprocess.run([sys.executable, "-m", "vtdp_ros.cli", "demo", "--out", str(out), "--no-policy"], cwd=REPO,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    summary = json.loads((out / "demo_summary.json").read_text())
    assert summary["planner"] == "grounded" and summary["planned"] is True
    assert [s["skill"] for s in summary["plan"]] == ["grasp", "move", "open"]  # the hand-checked OS plan
    assert isinstance(summary["task_success"], bool)
    assert summary["task_success"] == (summary["failure"] is None)
    assert summary["step_outcomes"] and summary["recorded_steps"] >= summary["path_length_steps"] > 0
    assert (summary["reject_reason"] is None) == summary["kept_by_filter"]
    if not summary["task_success"]:
        assert summary["reject_reason"] == "task_failed"
    png = (out / "demo.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    bag = Path(summary["bag"])
    assert bag.parent == out / "episode" and (bag / "metadata.yaml").is_file()
    with AnyReader([bag]) as reader:
        counts: dict[str, int] = {}
        for connection, _, _ in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    assert counts == summary["bag_messages"]
    assert counts[T.JOINT_STATES.name] == summary["recorded_steps"]
    assert counts[T.SKILL_PLAN.name] == 1 + summary["replans"]  # a replanned plan is recorded too
    assert "the task" in proc.stdout and str(out) in proc.stdout
