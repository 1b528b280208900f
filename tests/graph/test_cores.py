"""ROS-free cores of the graph: safety filter, watchdogs, cloud ops, merger, episode bags, config."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vtdp_ros.graph import cloud_ops
from vtdp_ros.graph.bagging import EpisodeBag, read_counts
from vtdp_ros.graph.cell import SensorSchedule
from vtdp_ros.graph.config import GraphConfigError, SafetyLimits, load_graph, load_safety, ros_params_yaml
from vtdp_ros.graph.merger import MergerSettings, TwinMerger
from vtdp_ros.graph.rates import RateSampler, percentiles_ms
from vtdp_ros.graph.ros_env import DomainLease, configure_ros_env
from vtdp_ros.graph.safety import (
    CommandWatchdog,
    PadContact,
    action_to_twist,
    filter_action,
    gripper_target_to_delta,
    pad_normal_in_tcp,
    twist_to_action,
)
from vtdp_ros.graph.watchdog import StaleWatchdog

LIMITS = SafetyLimits(
    max_linear_speed_m_s=0.2,
    max_angular_speed_rad_s=1.0,
    max_gripper_speed_m_s=0.1,
    stale_command_ms=250,
    max_pad_normal_force_n=20.0,
    stale_sensor_ms=500,
)
DT = 0.05


def test_safety_config_loads_and_names_bad_fields(tmp_path: Path) -> None:
    limits = load_safety()
    assert limits.max_pad_normal_force_n > 0 and limits.stale_command_ms > 0
    bad = tmp_path / "safety.yaml"
    bad.write_text("command: {max_linear_speed_m_s: fast}\n")
    with pytest.raises(GraphConfigError, match="max_linear_speed_m_s"):
        load_safety(bad)


def test_graph_configs_load() -> None:
    for name in ("sim", "sim_lockstep", "real"):
        config = load_graph(f"config/graphs/{name}.yaml")
        assert config.ros_env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
        assert config.processes
        assert "ros__parameters" in ros_params_yaml(config.parameters)


def test_velocity_bounds_scale_per_step() -> None:
    out = filter_action(np.array([0.03, 0.04, 0.0, 0.0, 0.0, 0.2, -0.02]), LIMITS, DT)
    assert np.linalg.norm(out.action[:3]) == pytest.approx(0.2 * DT)
    np.testing.assert_allclose(out.action[:3] / np.linalg.norm(out.action[:3]), [0.6, 0.8, 0.0])
    assert np.linalg.norm(out.action[3:6]) == pytest.approx(1.0 * DT)
    assert out.action[6] == pytest.approx(-0.1 * DT)
    assert set(out.flags) == {"linear_speed", "angular_speed", "gripper_speed"}
    assert filter_action(np.array([np.nan] * 7), LIMITS, DT).flags == ["invalid_command"]


def test_contact_limit_removes_motion_into_the_pad_and_closing() -> None:
    pushing = PadContact("left", 25.0, np.array([0.0, 1.0, 0.0]))
    action = np.array([0.002, 0.004, 0.001, 0.0, 0.0, 0.0, -0.003])
    out = filter_action(action, LIMITS, DT, [pushing])
    np.testing.assert_allclose(out.action[:3], [0.002, 0.0, 0.001])  # tangential motion kept
    assert out.action[6] == 0.0 and out.flags == ["contact_limit_left"]
    away = filter_action(np.array([0.0, -0.004, 0.0, 0, 0, 0, 0.002]), LIMITS, DT, [pushing])
    np.testing.assert_allclose(away.action, [0.0, -0.004, 0.0, 0, 0, 0, 0.002])  # retreat + opening allowed
    light = filter_action(action, LIMITS, DT, [PadContact("left", 5.0, np.array([0.0, 1.0, 0.0]))])
    np.testing.assert_allclose(light.action, action)


def test_pad_normal_in_tcp_frame() -> None:
    tcp = np.array([1.0, 0.0, 0.0, 0.0])  # 180 deg about x: tool pointing down
    pad = np.array([np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])  # pad z along base -y
    np.testing.assert_allclose(pad_normal_in_tcp(tcp, pad), [0.0, 1.0, 0.0], atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=6, max_size=6), st.floats(0.0, 0.3))
def test_twist_action_round_trip(values: list[float], offset_m: float) -> None:
    linear, angular = np.array(values[:3]), np.array(values[3:])
    action = twist_to_action(linear, angular, DT, offset_m)
    back_linear, back_angular = action_to_twist(action, DT, offset_m)
    np.testing.assert_allclose(back_linear, linear, atol=1e-9)
    np.testing.assert_allclose(back_angular, angular, atol=1e-9)


def test_tcp_velocity_includes_rotation_lever_arm() -> None:
    action = twist_to_action(np.zeros(3), np.array([0.0, 1.0, 0.0]), DT, 0.15)
    np.testing.assert_allclose(action[:3], np.cross([0, 1.0, 0], [0, 0, 0.15]) * DT)


def test_stale_command_watchdog_holds() -> None:
    watchdog = CommandWatchdog(250)
    action, stale = watchdog.current(0.0)
    assert not stale and not action.any()  # nothing received yet: hold, not "stale"
    watchdog.feed(np.ones(6), now_s=10.0)
    action, stale = watchdog.current(10.2)
    np.testing.assert_array_equal(action, np.ones(6))
    assert not stale
    action, stale = watchdog.current(10.3)
    np.testing.assert_array_equal(action, np.zeros(6))
    assert stale


def test_gripper_target_delta() -> None:
    assert gripper_target_to_delta(0.05, 0.08) == pytest.approx(-0.03)
    assert gripper_target_to_delta(None, 0.08) == 0.0


def test_stale_sensor_watchdog_transitions() -> None:
    watchdog = StaleWatchdog({"camera": 0.5, "tcp": 0.5}, start_s=0.0, startup_grace_s=2.0)
    assert watchdog.check(1.0) == []  # within the startup grace
    watchdog.feed("camera", 1.0)
    assert watchdog.check(1.4) == []
    assert watchdog.check(2.5) == [("camera", True), ("tcp", True)]
    watchdog.feed("camera", 3.1)
    assert watchdog.check(3.2) == [("camera", False)]
    assert watchdog.stale_inputs == ["tcp"]


def test_sensor_schedule_in_sim_time() -> None:
    schedule = SensorSchedule(30.0)
    due = [schedule.due(k * 0.05) for k in range(5)]
    assert due == [True] * 5  # 30 Hz sensor, 20 Hz steps: every step
    slow = SensorSchedule(10.0)
    assert [slow.due(k * 0.05) for k in range(5)] == [True, False, True, False, True]


def test_rate_sampler_and_percentiles() -> None:
    sampler = RateSampler()
    for k in range(31):
        sampler.add(k / 30.0 + (0.2 if k == 10 else 0.0))
    assert sampler.median_hz() == pytest.approx(30.0, rel=1e-6)
    assert percentiles_ms([0.01, 0.02, 0.03]) == pytest.approx([20.0, 29.8])


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 400), st.integers(1, 64), st.integers(0, 10_000))
def test_fps_matches_brute_force(n: int, k: int, seed: int) -> None:
    points = np.random.default_rng(seed).normal(size=(n, 3)).astype(np.float32)
    chosen = cloud_ops.farthest_point_sampling(points, k)
    assert chosen.shape == (k,)
    if n <= k:
        assert set(chosen.tolist()) == set(range(n))
        return
    expected = [0]
    dist = np.full(n, np.inf)
    for _ in range(1, k):
        dist = np.minimum(dist, ((points - points[expected[-1]]) ** 2).sum(axis=1))
        expected.append(int(np.argmax(dist)))
    assert len(set(chosen.tolist())) == k
    np.testing.assert_array_equal(chosen[:2], expected[:2])


def test_crop_prefilter_and_policy_cloud() -> None:
    region = cloud_ops.CropRegion.from_lists([0, 0, 0], [1, 1, 1], 0.1)
    points = np.array([[0.5, 0.5, 0.5], [2, 2, 2], [3.05, 3, 3], [-1, 0.5, 0.5]], np.float32)
    np.testing.assert_array_equal(cloud_ops.crop(points, region, np.array([3.0, 3.0, 3.0])), points[[0, 2]])
    dense = np.random.default_rng(0).uniform(0, 0.1, size=(5000, 3)).astype(np.float32)
    assert cloud_ops.voxel_prefilter(dense, 0.05, 100).shape[0] <= 8
    assert cloud_ops.voxel_prefilter(dense, 0.0, 100).shape == (100, 3)
    assert cloud_ops.policy_cloud(np.zeros((0, 3)), 4, np.array([1, 2, 3])).tolist() == [[1, 2, 3]] * 4
    with pytest.raises(ValueError, match="crop box"):
        cloud_ops.CropRegion.from_lists([0, 0, 1], [1, 1, 0], 0.1)


def test_transform_points_matches_matrix_product() -> None:
    transform = cloud_ops.pose_to_matrix(np.array([1.0, -2.0, 0.5]), np.array([0.1, 0.2, 0.3, 0.9]) / 0.9747)
    points = np.random.default_rng(1).normal(size=(100, 3)).astype(np.float32)
    expected = points @ transform[:3, :3].T + transform[:3, 3]
    np.testing.assert_allclose(cloud_ops.transform_points(transform, points), expected, atol=1e-5)


def test_merger_core_visual_and_tactile() -> None:
    settings_ = MergerSettings(cloud_ops.CropRegion.from_lists([-1, -1, 0.01], [1, 1, 1], 0.1), 16, 8, 1000, 0.0)
    merger = TwinMerger(settings_)
    points = np.random.default_rng(2).uniform(-0.5, 0.5, size=(500, 3)).astype(np.float32)
    assert merger.visual(points) is None  # extrinsic unknown
    merger.set_camera_pose(np.zeros(3), np.array([0, 0, 0, 1.0]))
    visual = merger.visual(points)
    assert visual.shape == (16, 3) and (visual[:, 2] >= 0.01).all()
    left, right = (
        (np.array([0, 0.02, 0.1]), np.array([0, 0, 0, 1.0])),
        (np.array([0, -0.02, 0.1]), np.array([0, 0, 0, 1.0])),
    )
    assert merger.add_pad_points("left", 5, np.array([[0.0, 0.0, -0.001]])) is None  # waits for the other pad
    assert merger.add_pad_points("right", 5, np.zeros((0, 3))) is None  # ... and for the poses of stamp 5
    assert merger.set_pad_pose("left", *left, stamp_ns=5) is None
    assert merger.add_pad_points("left", 6, np.zeros((0, 3))) is None  # interleaved next frame
    tactile = merger.set_pad_pose("right", *right, stamp_ns=5)
    assert tactile.shape == (8, 3)
    np.testing.assert_allclose(tactile, [[0.0, 0.02, 0.099]] * 8, atol=1e-6)
    latest = TwinMerger(settings_, pose_by_stamp=False)  # hardware: pad poses from kinematics, own stamps
    latest.set_pad_pose("left", *left)
    latest.set_pad_pose("right", *right)
    latest.add_pad_points("left", 9, np.zeros((0, 3)))
    assert latest.add_pad_points("right", 9, np.zeros((0, 3))).shape == (8, 3)


def test_merger_pairs_pads_under_any_interleaving() -> None:
    import random

    merger = TwinMerger(MergerSettings(cloud_ops.CropRegion.from_lists([-1, -1, 0], [1, 1, 1], 0.1), 16, 8, 100, 0.0))
    order = [(stream, t) for stream in ("lp", "lq", "rp", "rq") for t in range(40)]
    rng = random.Random(0)
    heads = {stream: 0 for stream in ("lp", "lq", "rp", "rq")}
    merged = []
    for _ in order:  # random interleaving that keeps each topic's own order
        stream = rng.choice([s for s, i in heads.items() if i < 40])
        t, heads[stream] = heads[stream], heads[stream] + 1
        side = "left" if stream[0] == "l" else "right"
        if stream[1] == "p":
            out = merger.add_pad_points(side, t, np.zeros((1, 3)))
        else:
            out = merger.set_pad_pose(side, np.zeros(3), np.array([0, 0, 0, 1.0]), t)
        if out is not None:
            merged.append(t)
    assert merged == list(range(40))


def test_episode_bag_is_renamed_only_when_finished(tmp_path: Path) -> None:
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    topics = {"/a": "std_msgs/msg/String", "/b": "std_msgs/msg/String"}
    bag = EpisodeBag(tmp_path, "ep1", topics)
    for i in range(3):
        bag.write("/a", i, serialize_message(String(data=str(i))))
    bag.write("/b", 5, serialize_message(String(data="x")))
    assert not (tmp_path / "ep1").exists() and (tmp_path / ".partial" / "ep1").is_dir()
    final = bag.finish()
    assert final == tmp_path / "ep1" and not (tmp_path / ".partial" / "ep1").exists()
    assert read_counts(final) == {"/a": 3, "/b": 1}
    crashed = EpisodeBag(tmp_path, "ep2", topics)
    crashed.write("/a", 1, serialize_message(String(data="y")))
    assert crashed.abandon() == tmp_path / ".partial" / "ep2"
    assert not (tmp_path / "ep2").exists() and read_counts(final) == {"/a": 3, "/b": 1}
    with pytest.raises(FileExistsError):
        EpisodeBag(tmp_path, "ep1", topics)
    with pytest.raises(ValueError, match="episode_id"):
        EpisodeBag(tmp_path, "../x", topics)


def test_episode_window_membership_preroll_and_gaps() -> None:
    from vtdp_ros.graph.bagging import EpisodeWindow

    window = EpisodeWindow(preroll_s=1.0)
    assert not window.offer("/a", 100, 1, b"old", 1)  # long before the start: dropped from the pre-roll
    assert not window.offer("/a", 2_000_000_000, 2, b"early", 2)  # delivered before the start event
    assert window.start(1_900_000_000) == [("/a", 2, b"early")]
    assert window.offer("/a", 2_100_000_000, 3, b"x", 4)
    assert window.missing() == {"/a": 1}  # sequence 3 still in flight
    assert window.offer("/a", 2_050_000_000, 4, b"late", 3) and window.missing() == {}
    assert not window.offer("/a", 1_000_000_000, 5, b"stale", 0)  # published before the start
    window.end(2_200_000_000)
    assert not window.offer("/a", 2_300_000_000, 6, b"after", 5)
    assert window.dropped_before == {"/a": 1} and window.dropped_after == {"/a": 1}
    window.close()
    assert not window.offer("/b", 3_000_000_000, 7, b"before", 10)
    window.start(3_100_000_000)
    assert window.offer("/b", 3_300_000_000, 8, b"third", 13)
    assert window.missing() == {"/b": 2}  # 11 and 12, published after the start, still in flight


def test_ros_env_defaults_and_domain_leases(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE", raising=False)
    assert configure_ros_env()["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert configure_ros_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    first, second = DomainLease(seed=1), DomainLease(seed=1)
    try:
        assert first.domain_id != second.domain_id
        assert int(os.environ["ROS_DOMAIN_ID"]) not in (first.domain_id, second.domain_id)  # this run's lease
    finally:
        first.release()
        second.release()
