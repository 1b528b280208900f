"""`vtdp planners compare` (Table 2): success = valid plan AND task success, one plan per (instruction, scene),
executions shared only where the backend cannot matter, the markdown table beside the paper's."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from vtdp_ros.commands.planners import PAPER_TABLE2, compare, markdown_table

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def figures():
    return compare(["OS"], 2, 0, ["grounded", "keyword"])


def test_success_is_valid_plan_and_task_success(figures):
    assert figures["episodes"] == 2 and figures["seeds"] == [0, 1] and list(figures["backends"]) == ["grounded",
                                                                                                      "keyword"]
    for data in figures["backends"].values():
        os_ = data["tasks"]["OS"]
        episodes = os_["episodes"]
        assert [e["seed"] for e in episodes] == [0, 1]
        assert os_["success_rate"] == sum(e["valid_plan"] and e["task_success"] for e in episodes) / 2
        assert os_["valid_plan_rate"] == 1.0 and os_["plan_skills"] == [["grasp", "move", "open"]]
        assert os_["plans_computed"] == 1  # offline planners read no image: one plan for the task, not per seed
        assert data["avg"] == os_["success_rate"]


def test_executions_are_shared_only_without_replanning(figures):
    grounded = figures["backends"]["grounded"]["tasks"]["OS"]["episodes"]
    keyword = figures["backends"]["keyword"]["tasks"]["OS"]["episodes"]
    # the two offline planners give the same OS plan; an episode that replanned went through its own backend
    expected_shared = sum(e["replans"] == 0 for e in grounded)
    assert figures["shared_executions"] == expected_shared
    assert figures["executions"] == 4 - expected_shared
    for a, b in zip(grounded, keyword, strict=True):
        if a["replans"] == 0:
            assert a == b


def test_markdown_table_beside_the_paper(figures):
    table = markdown_table(figures)
    assert "| planner | OS | Avg |" in table
    rate = figures["backends"]["grounded"]["tasks"]["OS"]["success_rate"]
    assert f"| **grounded** (all-MiniLM-L6-v2 + search; this repo) | {rate:.2f} |" in table
    for name, row in PAPER_TABLE2.items():
        assert f"| {name} (paper) | {row['OS']:.2f} |" in table


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vtdp_ros.cli", "planners", "compare", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=300)


def test_cli_saves_the_table_and_prints_json(tmp_path):
    table = tmp_path / "docs" / "t2.md"
    proc = _cli("--tasks", "os", "--episodes", "1", "--seed", "1", "--backends", "keyword", "--save", str(table),
                "--json")
    assert proc.returncode == 0, proc.stderr[-2000:]
    figures = json.loads(proc.stdout.strip().splitlines()[-1])
    assert figures["saved"] == str(table) and figures["tasks"] == ["OS"]
    assert table.read_text() == markdown_table(figures)


@pytest.mark.parametrize("args, says", [(["--tasks", "OS,XX"], "--tasks"), (["--backends", "grounded,gpt"],
                                                                              "--backends"),
                                        (["--episodes", "0"], "--episodes"), (["--tasks", "OS,OS"], "--tasks")])
def test_cli_bad_arguments_are_one_line(args, says):
    proc = _cli(*args)
    assert proc.returncode == 2 and says in proc.stderr and "Traceback" not in proc.stderr


def test_a_plan_that_does_not_bind_to_the_scene_is_an_invalid_plan_not_a_crash(monkeypatch):
    # SmolLM2 once planned open_lid (no target_object) for OS, which has no lid: the comparison stopped there
    import types

    from msgs_py.semantic import SkillPlan, SkillStep
    from vtdp_ros.commands import planners
    from vtdp_ros.planner import vask

    unbindable = SkillPlan(plan_id="x", instruction="stack", task="OS",
                           steps=[SkillStep("grasp", {"target_object": "block"}), SkillStep("open_lid", {})])
    monkeypatch.setattr(vask, "plan_task", lambda *args, **kwargs: types.SimpleNamespace(plan=unbindable))
    os_ = planners.compare(["OS"], 2, 0, ["keyword"])["backends"]["keyword"]["tasks"]["OS"]
    assert os_["valid_plan_rate"] == 0.0 and os_["success_rate"] == 0.0
    assert os_["failures"] == {"plan_unbindable": 2}
    assert all("lid_handle" in e["error"] for e in os_["episodes"])
