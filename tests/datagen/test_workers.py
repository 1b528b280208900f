"""`vtdp datagen --workers K`: worker processes give the same per-episode figures as one process, resume from
the manifest, and an executor factory that cannot reach a worker is a clear error."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from msgs_py.semantic import SkillPlan, SkillStep
from vtdp_ros.datagen.filtering import MANIFEST
from vtdp_ros.datagen.generate import INTERRUPTED, PlanExecutorFactory, generate
from vtdp_ros.datagen.recording import load_datagen_config

OS_PLAN = SkillPlan("test-os", "stack the block", [SkillStep("grasp", {"target_object": "block"}),
                                                    SkillStep("move", {"target_object": "platform"}),
                                                    SkillStep("open", {})], task="OS")
SEEDS = (1, 2)  # measured: seed 1 stacks the block (180 steps), seed 2 ends in a protective stop
FIGURES = ("kept", "reject_reason", "task_success", "path_length_steps", "recorded_steps", "mean_contact_force_n",
           "peak_contact_force_n", "mean_hand_force_n", "peak_hand_force_n", "protective_stop", "plan_skills", "bag",
           "failure")


def _fixed_plan(_world, _seed):
    return OS_PLAN


def _per_episode(out: Path) -> dict[str, dict]:
    episodes = json.loads((out / MANIFEST).read_text())["episodes"]
    return {e["episode_id"]: {k: e[k] for k in FIGURES} for e in episodes}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    config = load_datagen_config()
    out = {}
    figures = {}
    for workers in (1, 2):
        out[workers] = tmp_path_factory.mktemp(f"k{workers}")
        figures[workers] = generate("OS", len(SEEDS), SEEDS[0], out[workers], _fixed_plan, config,
                                    PlanExecutorFactory(), workers=workers)
    return out, figures


def test_one_and_two_workers_give_identical_episodes(runs):
    out, figures = runs
    one, two = _per_episode(out[1]), _per_episode(out[2])
    assert set(one) == {f"OS_seed{s:05d}" for s in SEEDS}
    assert one == two
    assert any(e["recorded_steps"] > 20 for e in one.values())  # real executions, not empty entries
    for key in ("episodes", "recorded", "kept", "rejected", "mean_contact_force_n_kept", "protective_stops"):
        assert figures[1][key] == figures[2][key], key
    assert figures[1]["workers"] == 1 and figures[2]["workers"] == 2
    assert figures[2]["kept_per_hour"] is not None and figures[2]["kept_per_hour"] >= 0
    for folder in out.values():  # every bag placed, nothing left half-written
        assert not (folder / ".partial").exists()
        for entry in json.loads((folder / MANIFEST).read_text())["episodes"]:
            assert (folder / entry["bag"] / "metadata.yaml").is_file()


def test_resume_skips_finished_and_runs_interrupted_again(runs, tmp_path):
    import shutil

    out, _ = runs
    folder = tmp_path / "resume"
    shutil.copytree(out[1], folder)
    manifest = json.loads((folder / MANIFEST).read_text())
    second = manifest["episodes"][1]
    before = {k: second[k] for k in FIGURES}
    second["reject_reason"] = INTERRUPTED  # as a run stopped by a signal leaves it
    (folder / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(FileExistsError):  # without resume the finished episode's bag is refused
        generate("OS", len(SEEDS), SEEDS[0], folder, _fixed_plan, load_datagen_config(), PlanExecutorFactory())
    figures = generate("OS", len(SEEDS), SEEDS[0], folder, _fixed_plan, load_datagen_config(), PlanExecutorFactory(),
                       resume=True)
    assert figures["resumed_finished"] == 1 and figures["ran"] == 1 and figures["episodes"] == 2
    again = _per_episode(folder)[second["episode_id"]]
    assert again == before  # recorded again from its seed: the same episode


def test_workers_need_a_picklable_executor_factory(tmp_path):
    with pytest.raises(ValueError, match="executor factory that pickles"):
        generate("OS", 2, 0, tmp_path, _fixed_plan, load_datagen_config(), lambda world: None, workers=2)
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        generate("OS", 1, 0, tmp_path, _fixed_plan, load_datagen_config(), PlanExecutorFactory(), workers=0)
