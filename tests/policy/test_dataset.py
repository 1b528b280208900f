"""VT-DP dataset: a recorded bag -> zarr round trip (the executed actions recovered exactly), sampler edge
padding, episode split, clear errors on bad shapes / NaN."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from msgs_py.semantic import SkillPlan, SkillStep
from sim_bridge.world import SimWorld
from vtdp_ros.datagen.filtering import MANIFEST
from vtdp_ros.datagen.generate import generate
from vtdp_ros.datagen.recording import load_datagen_config
from vtdp_ros.policy.dataset import (
    STATE_DIM,
    DatasetError,
    Episode,
    ReplayBuffer,
    SequenceSampler,
    kept_episodes,
    load_replay,
    read_episode,
    split_episodes,
    write_zarr,
)
from vtdp_ros.skills.executor import PlanExecutor

OS_PLAN = SkillPlan("test-os", "stack the block", [SkillStep("grasp", {"target_object": "block"}),
                                                    SkillStep("move", {"target_object": "platform"}),
                                                    SkillStep("open", {})], task="OS")
STEPS = 24  # a short episode: execution stops after this many commands (the bag is still finished)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 24-step OS episode recorded with the policy RGB stream, and the actions SimWorld executed."""
    out = tmp_path_factory.mktemp("bags")
    config = dataclasses.replace(load_datagen_config(), policy_rgb_size_px=32)
    executed: list[np.ndarray] = []
    original = SimWorld.step
    mp = pytest.MonkeyPatch()

    def recording_step(self, action):
        if len(executed) >= STEPS:
            raise RuntimeError("test: stop the episode")
        result = original(self, action)
        executed.append(np.asarray(result.executed_action, float))
        return result

    def planner(world, seed):  # after the scene's reset, so only the plan's commands are counted
        mp.setattr(SimWorld, "step", recording_step)
        return OS_PLAN

    with SimWorld(seed=0) as world:
        generate("OS", 1, 7, out, planner, config, lambda w: PlanExecutor(w, w.task), world=world)
    mp.undo()
    entry = json.loads((out / MANIFEST).read_text())["episodes"][0]
    return out, entry, np.array(executed)


def test_bag_round_trip_recovers_executed_actions(recorded, tmp_path):
    out, entry, executed = recorded
    episode = read_episode(out / entry["bag"], entry["episode_id"], entry["seed"])
    steps = entry["recorded_steps"]
    assert steps == STEPS + 1  # the command that raised was recorded, never executed
    assert episode.point_cloud.shape == (steps, 256, 3) and episode.tactile_point_cloud.shape == (steps, 128, 3)
    assert episode.state.shape == (steps, STATE_DIM) and episode.action.shape == (steps, 7)
    np.testing.assert_allclose(episode.action[:STEPS], executed, atol=1e-6)
    assert episode.skills[0] == "grasp" and episode.instruction == "stack the block"
    assert episode.img.shape == (steps, 32, 32, 3) and episode.img.dtype == np.uint8 and episode.img.std() > 1
    np.testing.assert_allclose(episode.state[0, :3], [0.45, 0.0, 0.25], atol=0.02)  # home TCP

    summary = write_zarr([episode, episode], tmp_path / "d.zarr")
    assert summary["episodes"] == 2 and summary["img"]
    replay = load_replay(tmp_path / "d.zarr")
    assert list(replay.episode_ends) == [steps, 2 * steps]
    np.testing.assert_array_equal(replay.data["action"][steps:], episode.action)
    np.testing.assert_array_equal(replay.data["img"][:steps], episode.img)
    assert replay.attrs["skill_names"][replay.data["skill_index"][0]] == "grasp"
    assert replay.attrs["instructions"] == ["stack the block"]
    with pytest.raises(DatasetError, match="exists"):
        write_zarr([episode], tmp_path / "d.zarr")


def test_manifest_lists_only_kept(recorded, tmp_path):
    out, entry, _ = recorded
    assert not entry["kept"] and kept_episodes(out / MANIFEST) == []  # execution stopped: rejected
    with pytest.raises(DatasetError, match="manifest not found"):
        kept_episodes(tmp_path / "none.json")


def _episode(steps: int, value: float = 0.0) -> Episode:
    return Episode("e", 0, "i", np.full((steps, 256, 3), value, np.float32), np.zeros((steps, 128, 3), np.float32),
                   np.zeros((steps, STATE_DIM), np.float32), np.zeros((steps, 7), np.float32), ["grasp"] * steps)


def test_nan_and_wrong_shapes_fail_clearly(tmp_path):
    bad = _episode(4)
    bad.point_cloud[2, 5, 1] = np.nan
    from vtdp_ros.policy.dataset import validate_episode

    with pytest.raises(DatasetError, match="point_cloud holds NaN/inf at 1 step"):
        validate_episode(bad, "x")
    short = _episode(4)
    short.tactile_point_cloud = np.zeros((4, 64, 3), np.float32)
    with pytest.raises(DatasetError, match=r"tactile_point_cloud has shape \(4, 64, 3\), expected \(4, 128, 3\)"):
        validate_episode(short, "x")
    write_zarr([_episode(5)], tmp_path / "ok.zarr")
    import zarr

    root = zarr.open_group(str(tmp_path / "ok.zarr"), mode="r+")
    del root["data/state"]
    root["data"].create_array("state", shape=(5, 3), dtype="float32")[...] = 0
    with pytest.raises(DatasetError, match=r"data/state has shape \(5, 3\), expected \(5, 22\)"):
        load_replay(tmp_path / "ok.zarr")
    with pytest.raises(DatasetError, match="not found"):
        load_replay(tmp_path / "missing.zarr")


def test_sampler_pads_at_episode_edges():
    # two episodes of 3 and 5 steps; each row's value is its global index
    replay = ReplayBuffer({"x": np.arange(8, dtype=np.float32)[:, None]}, np.array([3, 8]), {})
    sampler = SequenceSampler(replay, [0, 1], horizon=4, pad_before=1, pad_after=1, keys=["x"])
    windows = [sampler.indices(w).tolist() for w in range(len(sampler))]
    # episode 0 (rows 0..2): starts -1 and 0; episode 1 (rows 3..7): starts 2..5 relative -1..2
    assert windows == [[0, 0, 1, 2], [0, 1, 2, 2], [3, 3, 4, 5], [3, 4, 5, 6], [4, 5, 6, 7], [5, 6, 7, 7]]
    batch = sampler.batch(np.array([0, 5]))
    assert batch["x"].shape == (2, 4, 1) and batch["x"][1, :, 0].tolist() == [5, 6, 7, 7]
    only_second = SequenceSampler(replay, [1], horizon=4, pad_before=1, pad_after=1, keys=["x"])
    assert all(min(only_second.indices(w)) >= 3 for w in range(len(only_second)))  # never crosses episodes


def test_split_by_episode():
    train, val = split_episodes(20, 0.1, seed=3)
    assert len(val) == 2 and len(train) == 18 and not set(train) & set(val)
    assert sorted([*train, *val]) == list(range(20))
    assert len(split_episodes(1, 0.5)[0]) == 1  # always one training episode
    with pytest.raises(ValueError, match="val_ratio"):
        split_episodes(5, 1.0)
