"""One OS episode recorded as rosbag2 while the executor runs it; bags read back with rosbags AnyReader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from msgs_py import pointcloud2
from msgs_py import topics as T
from msgs_py.semantic import SkillPlan, SkillStep
from sim_bridge.world import SimWorld
from vtdp_ros.datagen.filtering import EXECUTION_ERROR, MANIFEST, REJECTED_DIR
from vtdp_ros.datagen.generate import PlanFailed, generate
from vtdp_ros.datagen.recording import load_datagen_config, per_step_topics, recorded_topics
from vtdp_ros.skills.executor import PlanExecutor

OS_PLAN = SkillPlan("test-os", "stack the block", [SkillStep("grasp", {"target_object": "block"}),
                                                    SkillStep("move", {"target_object": "platform"}),
                                                    SkillStep("open", {})], task="OS")


@pytest.fixture(scope="module")
def world():
    with SimWorld(seed=0) as w:
        yield w


@pytest.fixture(scope="module")
def recorded(world, tmp_path_factory):
    out = tmp_path_factory.mktemp("datagen")
    config = load_datagen_config()
    figures = generate("OS", 1, 0, out, lambda w, s: OS_PLAN, config, lambda w: PlanExecutor(w, w.task), world=world)
    return out, config, figures


def _read(bag: Path) -> list[tuple[str, str, int, object]]:
    with AnyReader([bag]) as reader:
        return [(c.topic, c.msgtype, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]


def test_bag_topics_types_counts_stamps(recorded):
    out, config, figures = recorded
    entry = json.loads((out / MANIFEST).read_text())["episodes"][0]
    assert figures["recorded"] == 1, entry  # kept or not: the recording itself must be whole
    bag = out / entry["bag"]
    assert bag.is_dir() and not (out / ".partial").exists()
    messages = _read(bag)
    types = {topic: msgtype for topic, msgtype, _, _ in messages}
    assert types == recorded_topics(config)
    steps = entry["recorded_steps"]
    # a failed plan is followed by the executor's settle holds (recorded, not part of the path length)
    assert steps >= entry["path_length_steps"] > 20
    counts = {topic: sum(m[0] == topic for m in messages) for topic in types}
    for topic in per_step_topics(config):
        assert counts[topic] == steps, topic
    assert counts[T.SKILL_PLAN.name] == 1 and counts[T.EPISODE_EVENTS.name] == 2
    states = [json.loads(m.data)["state"] for topic, _, _, m in messages if topic == T.SKILL_STATUS.name]
    assert states[0] == "running" and 1 <= states.count("running") <= len(OS_PLAN.steps)
    assert states[-1] != "running" and set(states) <= {"running", "succeeded", "failed", "aborted"}, states
    for topic in types:  # monotonic; strictly for the per-step topics (one message per control step)
        stamps = [t for m_topic, _, t, _ in messages if m_topic == topic]
        assert stamps == sorted(stamps), topic
        if topic in per_step_topics(config):
            assert len(set(stamps)) == len(stamps), topic
    joint_stamps = [t for topic, _, t, _ in messages if topic == T.JOINT_STATES.name]
    assert np.allclose(np.diff(joint_stamps), 50_000_000)  # 20 Hz sim time
    # header stamps equal the log time
    for _topic, _, t, msg in messages:
        if hasattr(msg, "header"):
            assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == t


def test_decoded_clouds_and_semantics(recorded):
    out, config, _ = recorded
    entry = json.loads((out / MANIFEST).read_text())["episodes"][0]
    messages = _read(out / entry["bag"])
    by_topic: dict[str, list] = {}
    for topic, _, _, msg in messages:
        by_topic.setdefault(topic, []).append(msg)
    visual = by_topic[T.POLICY_VISUAL.name][-1]
    tactile = by_topic[T.POLICY_TACTILE.name][len(by_topic[T.POLICY_TACTILE.name]) // 2]
    assert visual.width * visual.height == config.merger.n_visual == 256
    assert tactile.width * tactile.height == config.merger.n_tactile == 128
    assert visual.header.frame_id == T.BASE_FRAME
    xyz = np.frombuffer(bytes(tactile.data), np.float32).reshape(-1, tactile.point_step // 4)[:, :3]
    assert xyz.shape == (128, 3) and np.isfinite(xyz).all()
    events = [json.loads(m.data) for m in by_topic[T.EPISODE_EVENTS.name]]
    assert [e["event"] for e in events] == ["start", "end"]
    assert events[1]["success"] == entry["task_success"]
    assert json.loads(by_topic[T.SKILL_PLAN.name][0].data)["plan_id"] == "test-os"


@pytest.mark.xfail(strict=False, reason="Skills v2: the retrained F_p Grasp with the pre-v2 Move solves OS in 14 of "
                                        "20 seeds, not seed 0 (Move is not retrained yet)")
def test_the_recorded_os_episode_succeeds_gently(recorded):
    out, _, _ = recorded
    entry = json.loads((out / MANIFEST).read_text())["episodes"][0]
    assert entry["task_success"] and entry["kept"], entry
    assert entry["recorded_steps"] == entry["path_length_steps"] > 50
    messages = _read(out / entry["bag"])
    assert any(m.width > 0 for topic, _, _, m in messages if topic == T.pad_topics("left").points.name)
    states = [json.loads(m.data)["state"] for topic, _, _, m in messages if topic == T.SKILL_STATUS.name]
    assert states == ["running", "succeeded"] * 3
    assert abs(entry["mean_contact_force_n"] - 2.75) < 2.0  # F_p skills: ~2.5-4.3 N per pad


def test_pointcloud_helper_agrees(recorded):
    """The bag's bytes decode with msgs_py too (rclpy deserialization of the same CDR)."""
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader

    out, _, _ = recorded
    entry = json.loads((out / MANIFEST).read_text())["episodes"][0]
    with Reader(out / entry["bag"]) as reader:
        conn = next(c for c in reader.connections if c.topic == T.POLICY_VISUAL.name)
        _, _, raw = next(reader.messages(connections=[conn]))
    assert pointcloud2.msg_to_xyz(deserialize_message(raw, T.POLICY_VISUAL.msg_class)).shape == (256, 3)


def test_episode_that_raises_is_finalized_and_rejected(world, tmp_path, monkeypatch):
    calls = {"n": 0}
    original = SimWorld.step

    def failing_step(self, action):
        calls["n"] += 1
        if calls["n"] > 5:
            raise RuntimeError("simulated crash")
        return original(self, action)

    def planner(w, s):  # after the scene's reset (which steps the world too)
        monkeypatch.setattr(SimWorld, "step", failing_step)
        return OS_PLAN

    config = load_datagen_config()
    figures = generate("OS", 1, 3, tmp_path, planner, config, lambda w: PlanExecutor(w, w.task),
                       world=world)
    assert figures["rejected"] == {EXECUTION_ERROR: 1} and figures["kept"] == 0
    entry = json.loads((tmp_path / MANIFEST).read_text())["episodes"][0]
    assert entry["reject_reason"] == EXECUTION_ERROR and "simulated crash" in entry["failure"]
    bag = tmp_path / entry["bag"]
    assert bag.parent.name == REJECTED_DIR and (bag / "metadata.yaml").is_file()
    leftovers = [p for p in tmp_path.rglob("*") if ".partial" in p.parts or p.name.endswith(".tmp")]
    assert leftovers == []
    messages = _read(bag)
    events = [json.loads(m.data) for topic, _, _, m in messages if topic == T.EPISODE_EVENTS.name]
    assert [e["event"] for e in events] == ["start", "abort"]
    states = [json.loads(m.data)["state"] for topic, _, _, m in messages if topic == T.SKILL_STATUS.name]
    assert states == ["running", "aborted"]
    assert sum(topic == T.JOINT_STATES.name for topic, *_ in messages) == entry["recorded_steps"] == 6


def test_plan_failure_is_an_entry_without_bag(world, tmp_path):
    def planner(w, s):
        raise PlanFailed("no valid plan")

    figures = generate("OS", 2, 0, tmp_path, planner, load_datagen_config(), lambda w: None, world=world)
    assert figures["recorded"] == 0 and figures["rejected"] == {"plan_failed": 2}
    entries = json.loads((tmp_path / MANIFEST).read_text())["episodes"]
    assert [e["bag"] for e in entries] == [None, None]


def test_existing_bag_is_refused(recorded, world):
    out, config, _ = recorded
    with pytest.raises(FileExistsError):
        generate("OS", 1, 0, out, lambda w, s: OS_PLAN, config, lambda w: PlanExecutor(w, w.task), world=world)


def test_optional_camera_cloud_and_depth_images(world, tmp_path, monkeypatch):
    """camera_points_every_n_steps / tactile_depth_images add those topics (a 7-step episode: it crashes)."""
    import dataclasses

    original, calls = SimWorld.step, {"n": 0}

    def failing_step(self, action):
        calls["n"] += 1
        if calls["n"] > 6:
            raise RuntimeError("stop")
        return original(self, action)

    def planner(w, s):
        monkeypatch.setattr(SimWorld, "step", failing_step)
        return OS_PLAN

    config = dataclasses.replace(load_datagen_config(), camera_points_every_n_steps=4, tactile_depth_images=True)
    generate("OS", 1, 4, tmp_path, planner, config, lambda w: PlanExecutor(w, w.task), world=world)
    entry = json.loads((tmp_path / MANIFEST).read_text())["episodes"][0]
    messages = _read(tmp_path / entry["bag"])
    clouds = [m for topic, _, _, m in messages if topic == T.CAMERA_POINTS.name]
    assert len(clouds) == 2 and clouds[0].width > 10_000 and clouds[0].header.frame_id == T.CAMERA_DEPTH_FRAME
    depth = [m for topic, _, _, m in messages if topic == T.pad_topics("right").depth.name]
    assert len(depth) == entry["recorded_steps"] == 7 and depth[0].encoding == "32FC1"  # the 7th command raised


def test_interrupt_finishes_the_bag_and_propagates(world, tmp_path, monkeypatch):
    original = SimWorld.step

    def interrupted_step(self, action):
        raise KeyboardInterrupt

    def planner(w, s):
        monkeypatch.setattr(SimWorld, "step", interrupted_step)
        return OS_PLAN

    with pytest.raises(KeyboardInterrupt):
        generate("OS", 1, 5, tmp_path, planner, load_datagen_config(), lambda w: PlanExecutor(w, w.task), world=world)
    monkeypatch.setattr(SimWorld, "step", original)
    assert (tmp_path / REJECTED_DIR / "OS_seed00005" / "metadata.yaml").is_file()
    assert not (tmp_path / ".partial").exists()
    events = [json.loads(m.data)["event"] for topic, _, _, m in _read(tmp_path / REJECTED_DIR / "OS_seed00005")
              if topic == T.EPISODE_EVENTS.name]
    assert events == ["start", "abort"]
