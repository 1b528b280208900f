"""The sim graph over real DDS: real processes started by launch_scripts/sim_graph.py, an rclpy probe.

Real-time graph (config/graphs/sim.yaml): contract topics with type, frame and rate; malformed
clouds rejected; killing the camera process trips the merger's watchdog and the launcher reports it.
Lockstep graph (config/graphs/sim_lockstep.yaml): a twist moves the TCP as commanded; a recorded
episode reads back with rosbags with every topic and the right counts.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import ProcessGroup
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.serialization import deserialize_message
from scipy.spatial.transform import Rotation

from graph.harness import REPO, Launcher, Probe, call_trigger, set_remote_parameters
from msgs_py import geometry, pointcloud2, semantic
from msgs_py import topics as T
from msgs_py.stamps import header_from_cdr, time_to_ns
from sim_bridge.config import load_cell_config

SIM = "config/graphs/sim.yaml"
LOCKSTEP = "config/graphs/sim_lockstep.yaml"
PUBLISHED_GROUPS = ("sim_robot", "sim_tactile", "sim_camera", "merger")


def declared_rates_hz(config: str) -> dict[str, float]:
    """Rate of every published topic as the configuration declares it."""
    params = yaml.safe_load((REPO / config).read_text())["parameters"]
    control_hz = float(load_cell_config().robot.control.control_hz)
    tactile_hz = float(params["sim_tactile"]["rate_hz"])
    camera_hz = float(params["sim_depth_camera"]["rate_hz"])
    rates = {s.name: control_hz for s in T.GROUPS["sim_robot"]}
    rates.update({s.name: tactile_hz for s in T.GROUPS["sim_tactile"]})
    rates.update({s.name: camera_hz for s in T.GROUPS["sim_camera"]})
    rates[T.POLICY_VISUAL.name] = camera_hz
    rates[T.POLICY_TACTILE.name] = tactile_hz
    del rates[T.CAMERA_EXTRINSICS.name]  # latched, published once
    return rates


# ---- real-time graph ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def realtime(ros_domain: int) -> Iterator[tuple[Launcher, Probe]]:
    group = ProcessGroup()
    probe = Probe("rt_probe")
    try:
        launcher = Launcher(group, SIM)
        assert launcher.wait_line(r"\[graph\] READY", 90), launcher.lines[-30:]
        yield launcher, probe
    finally:
        probe.close()
        group.kill_all()


def test_contract_topics_publish_with_declared_type_frame_and_rate(realtime: tuple[Launcher, Probe]) -> None:
    _, probe = realtime
    specs = [s for g in PUBLISHED_GROUPS for s in T.GROUPS[g]]
    raw: dict[str, list[bytes]] = {s.name: [] for s in specs}
    arrivals: dict[str, list[float]] = {s.name: [] for s in specs}
    for spec in specs:

        def callback(data: bytes, name: str = spec.name) -> None:
            raw[name].append(data)
            arrivals[name].append(time.monotonic())

        probe.node.create_subscription(spec.msg_class, spec.name, callback, T.qos_profile(spec.qos), raw=True)
    probe.spin_for(4.0)
    rates = declared_rates_hz(SIM)
    problems = []
    for spec in specs:
        samples = raw[spec.name]
        if not samples:
            problems.append(f"{spec.name}: no messages")
            continue
        types = {info.topic_type for info in probe.node.get_publishers_info_by_topic(spec.name)}
        if types != {spec.msg_type}:
            problems.append(f"{spec.name}: publisher types {types}, contract {spec.msg_type}")
        deserialize_message(samples[0], spec.msg_class)  # the bytes really are that type
        if spec.msg_type == "rosgraph_msgs/msg/Clock":
            times_s = np.asarray(arrivals[spec.name])
        else:
            headers = [header_from_cdr(data) for data in samples]
            frames = {frame for _, frame in headers}
            if frames != {spec.frame_id}:
                problems.append(f"{spec.name}: frames {frames}, contract '{spec.frame_id}'")
            times_s = np.asarray([stamp for stamp, _ in headers]) / 1e9
        if spec.name in rates:
            measured = 1.0 / float(np.median(np.diff(times_s))) if len(times_s) > 2 else 0.0
            if abs(measured - rates[spec.name]) > 0.2 * rates[spec.name]:
                problems.append(f"{spec.name}: {measured:.1f} Hz, declared {rates[spec.name]:.1f} Hz")
    assert not problems, "\n".join(problems)


def _merger_values(probe: Probe) -> dict[str, str]:
    values: dict[str, str] = {}
    for array in probe.messages[T.DIAGNOSTICS.name]:
        for status in array.status:
            if status.name == "twin_merger: inputs":
                values = {kv.key: kv.value for kv in status.values}
    return values


def _bad_clouds() -> dict[str, object]:
    good = pointcloud2.xyz_to_msg(np.full((50, 3), 0.5), T.CAMERA_DEPTH_FRAME)
    wrong_step = pointcloud2.xyz_to_msg(np.full((50, 3), 0.5), T.CAMERA_DEPTH_FRAME)
    wrong_step.point_step = 8
    no_z = pointcloud2.xyz_to_msg(np.full((50, 3), 0.5), T.CAMERA_DEPTH_FRAME)
    no_z.fields = list(no_z.fields)[:2]
    nan_points = np.full((50, 3), 0.5)
    nan_points[3, 1] = np.nan
    dense_nan = pointcloud2.xyz_to_msg(nan_points, T.CAMERA_DEPTH_FRAME)
    dense_nan.is_dense = True
    wrong_frame = pointcloud2.xyz_to_msg(np.full((50, 3), 0.5), "map")
    assert good.is_dense
    return {"point_step": wrong_step, "fields": no_z, "is_dense": dense_nan, "header.frame_id": wrong_frame}


def test_malformed_clouds_are_rejected_without_crashing_the_merger(realtime: tuple[Launcher, Probe]) -> None:
    launcher, probe = realtime
    probe.listen(T.DIAGNOSTICS)
    probe.listen(T.POLICY_VISUAL, keep=False)
    publisher = probe.publisher(T.CAMERA_POINTS)
    bad = _bad_clouds()

    def all_rejected() -> bool:
        values = _merger_values(probe)
        return all(int(values.get(f"rejected_field_{field}", 0)) > 0 for field in bad)

    deadline = time.monotonic() + 20
    while not all_rejected() and time.monotonic() < deadline:
        for msg in bad.values():
            publisher.publish(msg)
            probe.spin_for(0.03)
    values = _merger_values(probe)
    assert all_rejected(), values
    before = len(probe.arrivals[T.POLICY_VISUAL.name])
    assert probe.spin_until(lambda: len(probe.arrivals[T.POLICY_VISUAL.name]) > before + 5, 10)
    assert not any("DIED" in line for line in launcher.lines), launcher.lines


def test_killing_the_camera_process_trips_the_watchdog_and_the_launcher_reports_it(
    realtime: tuple[Launcher, Probe],
) -> None:
    launcher, probe = realtime
    probe.listen(T.DIAGNOSTICS)

    def camera_stale() -> bool:
        return any(
            status.name == "twin_merger: input camera" and status.level == DiagnosticStatus.STALE
            for array in probe.messages[T.DIAGNOSTICS.name]
            for status in array.status
        )

    assert probe.spin_until(lambda: len(probe.messages[T.DIAGNOSTICS.name]) > 0, 10)
    assert not camera_stale()
    launcher.kill_process("sim_cell")  # the process that hosts sim_depth_camera_node (one shared world)
    assert probe.spin_until(camera_stale, 10), "merger never reported the camera input STALE"
    died = launcher.wait_line(r"\[graph\] DIED (\S+) exit=(-?\d+)", 10)
    assert died and died.group(1) == "sim_cell" and died.group(2) == "-9", launcher.lines[-20:]
    assert launcher.proc.wait(timeout=30) == 1
    assert launcher.wait_line(r"\[graph\] SHUTDOWN required process died", 5)


# ---- lockstep graph -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def lockstep(ros_domain: int, tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Launcher, Probe, Path]]:
    out_dir = tmp_path_factory.mktemp("episodes")
    group = ProcessGroup()
    probe = Probe("lockstep_probe")
    try:
        launcher = Launcher(group, LOCKSTEP, [f"recorder.out_dir={out_dir}"])
        assert launcher.wait_line(r"\[graph\] READY", 90), launcher.lines[-30:]
        for spec in (T.TCP_POSE, T.EPISODE_EVENTS, T.POLICY_VISUAL, T.POLICY_TACTILE):
            probe.listen(spec)
        assert set_remote_parameters(probe, T.SIM_ROBOT_NODE, {"task": "", "seed": 1})
        response = call_trigger(probe, T.SIM_RESET.name)
        assert response is not None and response.success, response
        assert probe.spin_until(lambda: len(probe.messages[T.TCP_POSE.name]) > 0, 10)
        yield launcher, probe, out_dir
    finally:
        probe.close()
        group.kill_all()


def _step(probe: Probe, twist_pub: object, linear_mps: list[float], wait_merged: bool = False) -> None:
    """One lockstep control step: send the twist, wait for its state (and merged clouds)."""
    stamps = {time_to_ns(m.header.stamp) for m in probe.messages[T.TCP_POSE.name]}
    twist_pub.publish(geometry.twist_to_msg(linear_mps, [0.0, 0.0, 0.0], T.TOOL0_FRAME))  # type: ignore[attr-defined]

    def new_stamp() -> int | None:
        fresh = [time_to_ns(m.header.stamp) for m in probe.messages[T.TCP_POSE.name]]
        fresh = [s for s in fresh if s not in stamps]
        return fresh[-1] if fresh else None

    assert probe.spin_until(lambda: new_stamp() is not None, 20), "no state after the command"
    if wait_merged:
        stamp = new_stamp()
        for spec in (T.POLICY_VISUAL, T.POLICY_TACTILE):
            assert probe.spin_until(
                lambda s=spec: any(time_to_ns(m.header.stamp) == stamp for m in probe.messages[s.name]), 20
            ), f"no {spec.name} for step {stamp}"


def test_twist_command_moves_the_tcp_as_commanded(lockstep: tuple[Launcher, Probe, Path]) -> None:
    _, probe, _ = lockstep
    twist_pub = probe.publisher(T.TWIST_CMD)
    p0, q0 = geometry.msg_to_pose(probe.messages[T.TCP_POSE.name][-1])
    velocity_mps, steps = np.array([0.06, 0.0, 0.04]), 20
    for _ in range(steps):
        _step(probe, twist_pub, velocity_mps.tolist())
    for _ in range(10):
        _step(probe, twist_pub, [0.0, 0.0, 0.0])
    p1, q1 = geometry.msg_to_pose(probe.messages[T.TCP_POSE.name][-1])
    dt_s = 1.0 / float(load_cell_config().robot.control.control_hz)
    expected = Rotation.from_quat(q0).as_matrix() @ (velocity_mps * steps * dt_s)  # tool0 axes = TCP axes
    assert np.linalg.norm((p1 - p0) - expected) < 0.1 * np.linalg.norm(expected), (p1 - p0, expected)
    assert (Rotation.from_quat(q1) * Rotation.from_quat(q0).inv()).magnitude() < 0.02


def test_recorded_episode_reads_back_with_every_topic_and_count(lockstep: tuple[Launcher, Probe, Path]) -> None:
    from rosbags.rosbag2 import Reader

    from vtdp_ros.graph.bagging import typestore

    _, probe, out_dir = lockstep
    events = probe.publisher(T.EPISODE_EVENTS)
    twist_pub, gripper_pub = probe.publisher(T.TWIST_CMD), probe.publisher(T.GRIPPER_CMD)

    def event(kind: str) -> semantic.EpisodeEvent | None:
        for msg in probe.messages[T.EPISODE_EVENTS.name]:
            decoded = semantic.decode(msg, expected=semantic.EpisodeEvent)
            if decoded.event == kind and decoded.episode_id == "episode_0001":
                return decoded
        return None

    events.publish(semantic.encode(semantic.EpisodeEvent("start", "episode_0001", task="none", seed=1)))
    assert probe.spin_until(lambda: event("recorder_opened") is not None, 20)
    gripper_pub.publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [0.06]))
    steps = 12
    for i in range(steps):
        _step(probe, twist_pub, [0.0, 0.02 if i % 2 else -0.02, 0.0], wait_merged=True)
    events.publish(semantic.encode(semantic.EpisodeEvent("end", "episode_0001", success=True)))
    assert probe.spin_until(lambda: event("recorder_closed") is not None, 20)
    closed = event("recorder_closed")
    assert closed is not None and closed.info["finished"]
    bag = Path(closed.info["path"])
    assert bag == out_dir / "episode_0001" and bag.is_dir()
    assert not (out_dir / ".partial" / "episode_0001").exists()

    recorded = yaml.safe_load((REPO / LOCKSTEP).read_text())["parameters"]["recorder"]["topics"]
    expected = {s.name: steps for s in T.resolve_topics(recorded)}
    expected.update({T.CAMERA_EXTRINSICS.name: 1, T.GRIPPER_CMD.name: 1, T.SKILL_PLAN.name: 0, T.SKILL_STATUS.name: 0})
    counts: dict[str, int] = {}
    store = typestore()
    with Reader(bag) as reader:
        assert {c.topic for c in reader.connections} == set(expected)
        for connection, _, data in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            store.deserialize_cdr(data, connection.msgtype)  # every message decodes
    assert {k: v for k, v in expected.items() if v} == counts
