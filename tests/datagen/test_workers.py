"""`vtdp datagen --workers K`: two worker processes, stopped by SIGTERM and resumed, give the same per-episode
figures as one process; resume skips finished episodes; an executor factory that cannot reach a worker is a
clear error."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from msgs_py.semantic import SkillPlan, SkillStep
from vtdp_ros.datagen.filtering import MANIFEST
from vtdp_ros.datagen.generate import INTERRUPTED, PlanExecutorFactory, ReplanSpec, generate, sharing_replan_backend
from vtdp_ros.datagen.recording import load_datagen_config

OS_PLAN = SkillPlan("test-os", "stack the block", [SkillStep("grasp", {"target_object": "block"}),
                                                    SkillStep("move", {"target_object": "platform"}),
                                                    SkillStep("open", {})], task="OS")
REPO = Path(__file__).resolve().parents[2]
SEEDS = (1, 2)  # measured: seed 1 stacks the block (180 steps), seed 2 ends in a protective stop
FIGURES = ("kept", "reject_reason", "task_success", "path_length_steps", "recorded_steps", "mean_contact_force_n",
           "peak_contact_force_n", "mean_hand_force_n", "peak_hand_force_n", "protective_stop", "plan_skills", "bag",
           "failure", "replans")


def _fixed_plan(_world, _seed):
    return OS_PLAN


def _per_episode(out: Path) -> dict[str, dict]:
    episodes = json.loads((out / MANIFEST).read_text())["episodes"]
    return {e["episode_id"]: {k: e[k] for k in FIGURES} for e in episodes}


def _cli(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "vtdp_ros.cli", "datagen", "--task", "OS", "--loopback", "--seed", str(SEEDS[0]),
            "--episodes", str(len(SEEDS)), "--out", str(out), "--json", *extra]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One process (workers 1, in-process), the plans of the loopback keyword planner (what --loopback uses)."""
    from vtdp_ros.planner.backends import open_planner
    from vtdp_ros.planner.knowledge_base import load_vask_config
    from vtdp_ros.planner.service import task_instruction
    from vtdp_ros.planner.vask import plan_task
    from vtdp_ros.skills.library import load_skill_library

    out = tmp_path_factory.mktemp("k1")
    library = load_skill_library()
    replan = ReplanSpec("keyword", task_instruction("OS"), "OS")  # the CLI replans by default (--replan)
    with open_planner("keyword", load_vask_config(), library) as backend, sharing_replan_backend(replan, backend):
        def planner(_world, _seed):  # the keyword fixture reads no image
            return plan_task(task_instruction("OS"), np.zeros((24, 32, 3), np.uint8), backend.client, library,
                             backend.config, task="OS").plan

        figures = generate("OS", len(SEEDS), SEEDS[0], out, planner, load_datagen_config(),
                           PlanExecutorFactory(replan=replan))
    return out, figures


@pytest.mark.timeout(1500)  # two CLI runs with two worker processes each: minutes on a loaded 2-core machine
def test_two_workers_interrupted_then_resumed_equal_one_worker(reference, tmp_path):
    ref_out, ref_figures = reference
    out = tmp_path / "k2"
    # its own session, so that a failure can end the workers too (they hold its pipes)
    run = subprocess.Popen(_cli(out, "--workers", "2"), cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 500  # two workers' start-up: seconds idle, minutes on a loaded machine
        while not ((out / ".partial").is_dir() and len(list((out / ".partial").iterdir())) >= 2):
            if run.poll() is not None or time.monotonic() > deadline:
                os.killpg(run.pid, signal.SIGKILL)
                pytest.fail(f"no two episodes started (exit {run.poll()}): {run.communicate(timeout=30)[1][-2000:]}")
            time.sleep(0.02)
        run.send_signal(signal.SIGTERM)  # to the parent only: it stops both workers
        _, err = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
            run.communicate(timeout=30)
    assert run.returncode == 128 + signal.SIGTERM and "interrupted by SIGTERM" in err, err[-2000:]
    assert "Traceback" not in err and not (out / ".partial").exists()
    stopped = json.loads((out / MANIFEST).read_text())["episodes"]
    interrupted = [e for e in stopped if e["reject_reason"] == INTERRUPTED]
    assert interrupted and all((out / e["bag"] / "metadata.yaml").is_file() for e in interrupted)
    resumed = subprocess.run(_cli(out, "--workers", "2", "--resume"), cwd=REPO, capture_output=True, text=True,
                             timeout=900)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    figures = json.loads(resumed.stdout.strip().splitlines()[-1])
    assert figures["workers"] == 2 and figures["ran"] == len(interrupted)
    assert _per_episode(out) == _per_episode(ref_out)  # demos independent of K and of the interruption
    assert any(e["recorded_steps"] > 20 for e in _per_episode(out).values())  # real executions
    for key in ("episodes", "recorded", "kept", "rejected", "mean_contact_force_n_kept", "protective_stops"):
        assert figures[key] == ref_figures[key], key
    assert figures["kept_per_hour"] is not None and ref_figures["kept_per_hour"] is not None


def test_resume_skips_finished_and_runs_interrupted_again(reference, tmp_path):
    ref_out, _ = reference
    folder = tmp_path / "resume"
    shutil.copytree(ref_out, folder)
    manifest = json.loads((folder / MANIFEST).read_text())
    second = manifest["episodes"][1]
    before = {k: second[k] for k in FIGURES}
    second["reject_reason"] = INTERRUPTED  # as a run stopped by a signal leaves it
    (folder / MANIFEST).write_text(json.dumps(manifest))
    planner = _plan_of(folder, manifest)
    with pytest.raises(FileExistsError):  # without resume the finished episode's bag is refused
        generate("OS", len(SEEDS), SEEDS[0], folder, planner, load_datagen_config(), PlanExecutorFactory())
    figures = generate("OS", len(SEEDS), SEEDS[0], folder, planner, load_datagen_config(), PlanExecutorFactory(),
                       resume=True)
    assert figures["resumed_finished"] == 1 and figures["ran"] == 1 and figures["episodes"] == 2
    assert _per_episode(folder)[second["episode_id"]] == before  # recorded again from its seed: the same episode


def _plan_of(folder: Path, manifest: dict):
    """The plan the reference run recorded (read back from its bag), as a fixed planner."""
    from rosbags.highlevel import AnyReader

    from msgs_py import semantic
    from msgs_py import topics as T

    entry = manifest["episodes"][0]
    with AnyReader([folder / entry["bag"]]) as reader:
        conns = [c for c in reader.connections if c.topic == T.SKILL_PLAN.name]
        raw = next(reader.messages(connections=conns))
        plan = semantic.decode(reader.deserialize(raw[2], conns[0].msgtype).data, semantic.SkillPlan)
    return lambda _world, _seed: plan


def test_workers_need_a_picklable_executor_factory(tmp_path):
    with pytest.raises(ValueError, match="executor factory that pickles"):
        generate("OS", 2, 0, tmp_path, _fixed_plan, load_datagen_config(), lambda world: None, workers=2)
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        generate("OS", 1, 0, tmp_path, _fixed_plan, load_datagen_config(), PlanExecutorFactory(), workers=0)
