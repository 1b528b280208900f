"""`vtdp datagen --via graph` records the same episodes as the in-process path (VASK v2 items 5 and 6).

Two seeded OS episodes (seeds 3 and 4) with a short fixed plan (the learned Grasp for 20 control steps from the
home pose, no scripted approach; settle_steps 5), recorded in-process (vtdp_ros.datagen.generate) and through
the lockstep graph (sim_cell with the SIM ONLY privileged state, twin_merger, recorder_node,
skill_executor_node; no planner process: the driver publishes the plan), the graph run with ``workers=2``: two
graphs, each in a ROS domain of its own, one episode each. The bags are compared per seed, not the task's success:

- topics: the same, except /vtdp/episode_events, which recorder_node acts on and keeps out of the bag;
- counts and stamps: commands equal; every observation topic holds exactly one more message in the graph bag,
  the observation the cell published after the last command (stamped one control period later);
- per-step values at equal stamps: every numeric field within 1e-9 (poses, joints, wrenches, commands) and every
  point-cloud byte equal; the plan and the skill statuses equal; the manifest's figures equal.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from msgs_py.semantic import SkillPlan, SkillStep
from sim_bridge.config import config_dir
from vtdp_ros.datagen.generate import episode_id, generate
from vtdp_ros.datagen.graph import generate_via_graph
from vtdp_ros.datagen.recording import load_datagen_config
from vtdp_ros.skills.executor import PlanExecutor, load_executor_config

pytestmark = pytest.mark.timeout(600)  # the module fixture runs both episodes in the first test's setup

TASK, SEEDS = "OS", (3, 4)
STEPS = [SkillStep("grasp", {"target_object": "block"})]
TOLERANCE = 1e-9
EVENTS = "/vtdp/episode_events"
COMMANDS = ("/servo_node/delta_twist_cmds", "/gripper/command")
SEMANTIC = ("/vtdp/skill_plan", "/vtdp/skill_status", "/vtdp/extrinsics/camera_depth_optical_frame")


def _plan(task: str, seed: int, eid: str) -> SkillPlan:
    return SkillPlan(eid, "grasp the block", STEPS, task=task)


def _messages(bag: Path) -> dict[str, list[tuple[int, Any]]]:
    from rosbags.highlevel import AnyReader

    out: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([bag]) as reader:
        for connection, stamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append((stamp, reader.deserialize(raw, connection.msgtype)))
    return out


def _flatten(value: Any, path: str = "") -> list[tuple[str, Any]]:
    """(field path, leaf) of a deserialized message: numbers, strings, byte arrays."""
    if isinstance(value, np.ndarray):
        return [(path, value)]
    if isinstance(value, (int, float, str, bool)):
        return [(path, value)]
    if isinstance(value, (list, tuple)):
        return [item for i, v in enumerate(value) for item in _flatten(v, f"{path}[{i}]")]
    if dataclasses.is_dataclass(value):
        return [item for f in dataclasses.fields(value) if f.name != "__msgtype__"
                for item in _flatten(getattr(value, f.name), f"{path}.{f.name}")]
    return [(path, value)]


def _largest_difference(a: Any, b: Any) -> float:
    worst = 0.0
    for (path_a, x), (path_b, y) in zip(_flatten(a), _flatten(b), strict=True):
        assert path_a == path_b
        if isinstance(x, np.ndarray):
            assert x.shape == y.shape, path_a
            if x.dtype == np.uint8:  # point-cloud bytes: equal
                assert np.array_equal(x, y), f"{path_a}: bytes differ"
            elif x.size:
                worst = max(worst, float(np.max(np.abs(x.astype(float) - y.astype(float)))))
        elif isinstance(x, float):
            worst = max(worst, abs(x - y)) if not (math.isnan(x) and math.isnan(y)) else worst
        else:
            assert x == y, f"{path_a}: {x!r} != {y!r}"
    return worst


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory, ros_domain: int) -> dict[str, Any]:
    folder = tmp_path_factory.mktemp("via")
    data = yaml.safe_load((config_dir() / "executor.yaml").read_text())
    # a short episode (25 control steps: the learned Grasp for 20 from the home pose, no scripted approach, then 5
    # settle steps): every lockstep step is a round trip through four processes, 2.5 s per step at load average 9
    # on 2 cores; a full approach + grasp (~90 steps) took over 120 s on the CI runner. Equality needs no success.
    data["settle_steps"] = 5
    data["scripted_approach"]["enabled"] = False
    data["transitions"]["timeout_steps"]["grasp"] = 20
    executor_yaml = folder / "executor.yaml"
    executor_yaml.write_text(yaml.safe_dump(data))
    executor_config = load_executor_config(executor_yaml)
    config = load_datagen_config()
    inprocess = generate(TASK, len(SEEDS), SEEDS[0], folder / "inprocess", lambda world, seed: _plan(TASK, seed,
                                                                                        episode_id(TASK, seed)),
                         config, lambda world: PlanExecutor(world, world.task, executor_config))
    graph = generate_via_graph(TASK, len(SEEDS), SEEDS[0], folder / "graph", config, "grasp the block",
                               fixed_plan=_plan, executor_config=executor_yaml, episode_timeout_s=240.0, workers=2)
    out: dict[str, Any] = {"figures": {"inprocess": inprocess, "graph": graph}}
    for name, figures in out["figures"].items():
        entries = {e["seed"]: e for e in json.loads(Path(figures["manifest"]).read_text())["episodes"]}
        assert sorted(entries) == list(SEEDS), name
        out[name] = {seed: {"entry": entry, "messages": _messages(Path(figures["out"]) / entry["bag"])}
                     for seed, entry in entries.items()}
    return out


def test_two_graphs_in_their_own_domains(bags, ros_domain):
    figures = bags["figures"]["graph"]
    assert figures["workers"] == 2 and figures["episodes"] == 2
    domains = figures["ros_domain_ids"]
    assert len(set(domains)) == 2 and ros_domain not in domains  # leased, neither the test run's own
    assert figures["episodes_per_graph"] == [1, 1]  # both graphs recorded


@pytest.mark.parametrize("seed", SEEDS)
def test_same_topics_and_counts(bags, seed):
    a, b = bags["inprocess"][seed]["messages"], bags["graph"][seed]["messages"]
    assert set(a) - set(b) == {EVENTS} and set(b) <= set(a)
    commands = [t for t, _ in a[COMMANDS[0]]]
    assert len(commands) >= 20  # the grasp's 20 steps (+ settle): a real, policy-driven episode
    for topic in COMMANDS:
        assert [t for t, _ in b[topic]] == [t for t, _ in a[topic]] == commands, topic
    observations = [t for t in a if t not in (*COMMANDS, *SEMANTIC, EVENTS)]
    assert len(observations) == 12  # robot state x4, pads x3 x2, policy clouds x2
    for topic in observations:
        stamps_a, stamps_b = [t for t, _ in a[topic]], [t for t, _ in b[topic]]
        assert stamps_a == commands, topic  # in-process: the observation paired with each command
        assert stamps_b[:-1] == stamps_a and stamps_b[-1] == commands[-1] + 50_000_000, topic
    for topic in SEMANTIC:
        assert len(b[topic]) == len(a[topic]), topic


@pytest.mark.parametrize("seed", SEEDS)
def test_same_per_step_values(bags, seed):
    a, b = bags["inprocess"][seed]["messages"], bags["graph"][seed]["messages"]
    worst: dict[str, float] = {}
    for topic in a:
        if topic in (EVENTS, "/vtdp/skill_status"):
            continue
        by_stamp = dict(b[topic])
        worst[topic] = max(_largest_difference(msg, by_stamp[stamp]) if topic != "/vtdp/skill_plan"
                           else _largest_difference(msg, b[topic][0][1]) for stamp, msg in a[topic])
    assert max(worst.values()) <= TOLERANCE, worst
    statuses = [[json.loads(m.data) for _, m in bags[k][seed]["messages"]["/vtdp/skill_status"]]
                for k in ("inprocess", "graph")]
    assert statuses[0] == statuses[1]


@pytest.mark.parametrize("seed", SEEDS)
def test_same_manifest_figures(bags, seed):
    a, b = bags["inprocess"][seed]["entry"], bags["graph"][seed]["entry"]
    for key in ("episode_id", "kept", "reject_reason", "task_success", "path_length_steps", "recorded_steps",
                "mean_contact_force_n", "peak_contact_force_n", "mean_hand_force_n", "peak_hand_force_n",
                "protective_stop", "plan_skills"):
        assert a[key] == b[key], key
    assert bags["figures"]["graph"]["via"] == "graph"


@pytest.mark.parametrize("seed", SEEDS)
def test_the_graph_bag_is_the_same_training_episode(bags, seed):
    """`vtdp dataset build` reads the graph bag (merged clouds at every commanded stamp) into the in-process
    bag's episode: the same clouds, proprioception and actions."""
    from vtdp_ros.policy.dataset import read_episode

    folders = {k: Path(bags["figures"][k]["out"]) / bags[k][seed]["entry"]["bag"] for k in ("inprocess", "graph")}
    a, b = (read_episode(folder, seed=seed) for folder in folders.values())
    for field in ("point_cloud", "tactile_point_cloud", "state", "action"):
        x, y = getattr(a, field), getattr(b, field)
        assert x.shape == y.shape and np.allclose(x, y, atol=TOLERANCE, equal_nan=True), field
    assert a.skills == b.skills
