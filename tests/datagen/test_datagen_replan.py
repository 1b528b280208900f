"""`vtdp datagen` replans after a failed skill, as `vtdp vask run` does (--replan, the default): the worker's
own planner backend gives the new plan, the bag records both plans, the manifest counts the replan; with
--no-replan the failed step ends the episode. The failure is forced by a 3-step Grasp time-out in an
executor-config copy, so the test does not depend on how well the committed checkpoints do."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from msgs_py import semantic
from msgs_py import topics as T
from vtdp_ros.datagen.filtering import MANIFEST
from vtdp_ros.datagen.generate import PlanExecutorFactory, ReplanSpec, generate, sharing_replan_backend
from vtdp_ros.datagen.recording import load_datagen_config
from vtdp_ros.planner.service import task_instruction

REPO = Path(__file__).resolve().parents[2]


def _short_grasp_config(tmp_path: Path) -> Path:
    config = yaml.safe_load((REPO / "config" / "executor.yaml").read_text())
    config["transitions"]["timeout_steps"]["grasp"] = 3  # no grasp finishes in 3 control steps
    path = tmp_path / "executor.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


def _plans_in_bag(bag: Path) -> list[str]:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == T.SKILL_PLAN.name]
        return [semantic.decode(reader.deserialize(raw, conn.msgtype).data, semantic.SkillPlan).plan_id
                for conn, _, raw in reader.messages(connections=conns)]


def _run(tmp_path: Path, name: str, replan: ReplanSpec | None) -> dict:
    from vtdp_ros.planner.backends import open_planner
    from vtdp_ros.planner.knowledge_base import load_vask_config
    from vtdp_ros.planner.vask import plan_task
    from vtdp_ros.skills.library import load_skill_library

    library = load_skill_library()
    out = tmp_path / name
    with open_planner("keyword", load_vask_config(), library) as backend, sharing_replan_backend(replan, backend):
        def planner(_world, _seed):  # the keyword fixture reads no image
            return plan_task(task_instruction("OS"), np.zeros((24, 32, 3), np.uint8), backend.client, library,
                             backend.config, task="OS").plan

        factory = PlanExecutorFactory(_short_grasp_config(tmp_path), None, replan)
        figures = generate("OS", 1, 1, out, planner, load_datagen_config(), factory)
    (entry,) = json.loads((out / MANIFEST).read_text())["episodes"]
    assert figures["replans"] == entry["replans"] and figures["kept_after_replan"] == 0
    return {**entry, "plans": _plans_in_bag(out / entry["bag"])}


def test_a_failed_grasp_is_replanned_once_and_recorded(tmp_path):
    spec = ReplanSpec("keyword", task_instruction("OS"), "OS")
    assert pickle.loads(pickle.dumps(PlanExecutorFactory(None, None, spec))) == PlanExecutorFactory(None, None, spec)
    replanned = _run(tmp_path, "replan", spec)
    assert replanned["replans"] == 1                        # transitions.max_replans: 1
    assert replanned["failure"] == "grasp:timeout" and not replanned["kept"]
    assert len(replanned["plans"]) == 2 and replanned["plans"][1] == f"{replanned['plans'][0]}-replan1"
    once = _run(tmp_path, "no_replan", None)
    assert once["replans"] == 0 and once["failure"] == "grasp:timeout" and len(once["plans"]) == 1
    assert replanned["recorded_steps"] > once["recorded_steps"]  # the second plan's grasp ran too


def test_a_process_that_opened_a_replan_backend_exits():
    """The keyword fixture serves HTTP from a non-daemon thread: the backend must be closed before the
    interpreter joins it (a plain atexit handler runs after that join, and a datagen worker never exited)."""
    code = ("from vtdp_ros.datagen.generate import ReplanSpec, _replan_backend\n"
            "_replan_backend(ReplanSpec('keyword', 'Grasp the block and stack it onto the platform', 'OS'))\n"
            "print('opened')\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "opened" in done.stdout, done.stderr[-2000:]


def _first_visual_cloud(bag: Path) -> bytes:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == T.POLICY_VISUAL.name]
        return bytes(next(iter(reader.messages(connections=conns)))[2])


def test_the_graph_replans_inside_the_episode_and_the_next_episode_gets_its_scene(tmp_path, ros_domain):
    """Through the graph (vlm_planner_node answers the replan request): the replanned plan runs inside its
    episode only. Regression: skill_executor_node queued the replan's re-publication as an episode of its own
    (a bag '<id>-replan1' that waited 30 s for the cell), reset the cell back to that scene, and the next
    episodes repeated the first one's scene."""
    from vtdp_ros.datagen.graph import generate_via_graph

    config = yaml.safe_load(_short_grasp_config(tmp_path).read_text())
    config["scripted_approach"]["enabled"] = False  # a short episode: the 3-step grasp from home, twice
    executor_yaml = tmp_path / "executor_short.yaml"
    executor_yaml.write_text(yaml.safe_dump(config))
    out = tmp_path / "graph"
    figures = generate_via_graph("OS", 2, 1, out, load_datagen_config(), task_instruction("OS"),
                                 {"planner": "keyword"}, executor_config=executor_yaml, replan=True,
                                 episode_timeout_s=240.0)
    entries = {e["seed"]: e for e in json.loads((out / MANIFEST).read_text())["episodes"]}
    # each entry in the message: this count came out 1 in about one clean-clone run of four (under xdist load),
    # and the entry with replans 0 (its failure, replan_errors) is what says why
    assert sorted(entries) == [1, 2] and figures["replans"] == 2, (figures, entries)
    for entry in entries.values():
        assert entry["replans"] == 1 and entry["failure"] == "grasp:timeout", entry
        assert _plans_in_bag(out / entry["bag"]) == [entry["episode_id"], f"{entry['episode_id']}-replan1"]
    bags = [p.name for p in (*out.iterdir(), *(out / "rejected").iterdir()) if p.is_dir() and p.name != "rejected"]
    assert sorted(bags) == ["OS_seed00001", "OS_seed00002"], bags  # no episode of its own for a replan
    first, second = (_first_visual_cloud(out / entries[s]["bag"]) for s in (1, 2))
    assert first != second  # seed 2's scene, not seed 1's again
