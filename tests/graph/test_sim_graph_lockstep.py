"""The lockstep sim graph over real DDS (config/graphs/sim_lockstep.yaml): sensors publish at their
declared rates in sim time; a TwistStamped moves the TCP as commanded; a recorded episode is a bag
that rosbags reads back with every topic and the published message counts.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml
from ros_process_group import ProcessGroup
from scipy.spatial.transform import Rotation

from graph.graph_expect import LOCKSTEP, PUBLISHED_GROUPS, declared_rates_hz
from graph.harness import REPO, Launcher, Probe, call_trigger, set_remote_parameters
from msgs_py import geometry, semantic
from msgs_py import topics as T
from msgs_py.stamps import header_from_cdr, time_to_ns
from sim_bridge.config import load_cell_config


# ---- lockstep graph -----------------------------------------------------------------------------
def _recorded_topics() -> list[T.TopicSpec]:
    return T.resolve_topics(yaml.safe_load((REPO / LOCKSTEP).read_text())["parameters"]["recorder"]["topics"])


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
        stream_specs = [s for g in PUBLISHED_GROUPS for s in T.GROUPS[g] if s.qos != "latched" and s != T.CLOCK]
        subs = [probe.collect_headers(spec) for spec in stream_specs]
        probe.listen(T.CLOCK, qos="record")
        assert probe.wait_matched(subs)
        _reset(probe, "", 1)
        assert probe.spin_until(lambda: len(probe.messages[T.TCP_POSE.name]) > 0, 10)
        yield launcher, probe, out_dir
    finally:
        probe.close()
        group.kill_all()


def _reset(probe: Probe, task: str, seed: int) -> None:
    """Reset the cell through the sim_robot parameters and the /sim/reset Trigger service."""
    assert set_remote_parameters(probe, T.SIM_ROBOT_NODE, {"task": task, "seed": seed})
    response = call_trigger(probe, T.SIM_RESET.name)
    assert response is not None and response.success, response
    done = semantic.decode(response.message, expected=semantic.EpisodeEvent)
    assert (done.event, done.task, done.seed) == ("reset_done", task, seed)


def _step(probe: Probe, twist_pub: object, linear_mps: list[float]) -> None:
    """One lockstep control step: send the twist, wait for the state it produces."""
    poses = probe.messages[T.TCP_POSE.name]
    seen = len(poses)
    twist_pub.publish(geometry.twist_to_msg(linear_mps, [0.0, 0.0, 0.0], T.TOOL0_FRAME))  # type: ignore[attr-defined]
    assert probe.spin_until(lambda: len(poses) > seen, 20), "no state after the command"


def test_sensors_publish_at_declared_rates_in_sim_time(lockstep: tuple[Launcher, Probe, Path]) -> None:
    _, probe, _ = lockstep
    specs = [s for g in PUBLISHED_GROUPS for s in T.GROUPS[g] if s.name != T.CAMERA_EXTRINSICS.name]
    twist_pub = probe.publisher(T.TWIST_CMD)
    _wait_merger(probe)
    # every stream delivering before the measured window: the probe's readers can match a topic's writer side
    # a moment after get_publisher_count() says matched (a clean-clone CI run once got no /joint_states at all)
    streams = [s for s in specs if s != T.CLOCK]
    counts = {spec.name: len(probe.headers[spec.name]) for spec in streams}
    for _ in range(40):
        _step(probe, twist_pub, [0.0, 0.0, 0.0])
        if all(len(probe.headers[spec.name]) > counts[spec.name] for spec in streams):
            break
    _wait_merger(probe)
    before = {spec.name: len(probe.headers[spec.name]) for spec in specs}
    clocks_before = len(probe.messages[T.CLOCK.name])
    for _ in range(30):  # 1.5 s of sim time
        _step(probe, twist_pub, [0.0, 0.0, 0.0])
    _wait_merger(probe)
    rates = declared_rates_hz(LOCKSTEP)
    problems = []
    for spec in specs:
        if spec == T.CLOCK:
            times_s = np.asarray([time_to_ns(m.clock) for m in probe.messages[T.CLOCK.name][clocks_before:]]) / 1e9
        else:
            headers = probe.headers[spec.name][before[spec.name] :]
            if {frame for _, frame in headers} != {spec.frame_id}:
                problems.append(f"{spec.name}: frames {set(f for _, f in headers)}, contract '{spec.frame_id}'")
            times_s = np.asarray([stamp for stamp, _ in headers]) / 1e9
        measured = 1.0 / float(np.median(np.diff(times_s))) if len(times_s) > 2 else 0.0
        if abs(measured - rates[spec.name]) > 0.2 * rates[spec.name]:
            problems.append(f"{spec.name}: {measured:.1f} Hz in sim time, declared {rates[spec.name]:.1f} Hz")
    assert not problems, "\n".join(problems)


def _wait_merger(probe: Probe) -> None:
    """Lockstep publishes nothing between steps: wait until the last frames of the last step (camera
    and pads, sampled within one sensor period before the state's stamp) and the merger's outputs
    for exactly those frames have arrived."""
    last_ns = time_to_ns(probe.messages[T.TCP_POSE.name][-1].header.stamp)
    rates = declared_rates_hz(LOCKSTEP)
    pairs = ((T.POLICY_VISUAL, T.CAMERA_POINTS), (T.POLICY_TACTILE, T.pad_topics("left").points))

    def caught_up() -> bool:
        for out, src in pairs:
            frames, outputs = probe.headers[src.name], probe.headers[out.name]
            if not frames or frames[-1][0] <= last_ns - 1e9 / rates[src.name] - 1e6:
                return False  # the step's last sensor frame has not reached the probe yet
            if not outputs or outputs[-1][0] != frames[-1][0]:
                return False
        return True

    assert probe.spin_until(caught_up, 30), {s.name: probe.headers[s.name][-3:] for pair in pairs for s in pair}
    probe.spin_for(0.2)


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
    recorded = _recorded_topics()
    events = probe.publisher(T.EPISODE_EVENTS)
    twist_pub, gripper_pub = probe.publisher(T.TWIST_CMD), probe.publisher(T.GRIPPER_CMD)

    def event(kind: str) -> semantic.EpisodeEvent | None:
        for msg in probe.messages[T.EPISODE_EVENTS.name]:
            decoded = semantic.decode(msg, expected=semantic.EpisodeEvent)
            if decoded.event == kind and decoded.episode_id == "episode_0001":
                return decoded
        return None

    _wait_merger(probe)  # nothing in flight before the episode starts
    first_ns = time_to_ns(probe.messages[T.TCP_POSE.name][-1].header.stamp)  # sim time at the start
    events.publish(semantic.encode(semantic.EpisodeEvent("start", "episode_0001", task="none", seed=1)))
    assert probe.spin_until(lambda: event("recorder_opened") is not None, 20)
    gripper_pub.publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [0.06]))
    steps = 12
    for i in range(steps):
        _step(probe, twist_pub, [0.0, 0.02 if i % 2 else -0.02, 0.0])
    _wait_merger(probe)
    last_ns = time_to_ns(probe.messages[T.TCP_POSE.name][-1].header.stamp)
    events.publish(semantic.encode(semantic.EpisodeEvent("end", "episode_0001", success=True)))
    assert probe.spin_until(lambda: event("recorder_closed") is not None, 60)
    closed = event("recorder_closed")
    assert closed is not None and closed.info["finished"]
    bag = Path(closed.info["path"])
    assert bag == out_dir / "episode_0001" and bag.is_dir()
    assert not (out_dir / ".partial" / "episode_0001").exists()

    stamps: dict[str, list[int]] = {}
    store = typestore()
    with Reader(bag) as reader:
        assert {c.topic for c in reader.connections} == {spec.name for spec in recorded}
        for connection, _, data in reader.messages():
            store.deserialize_cdr(data, connection.msgtype)  # every message decodes
            headerless = connection.msgtype in ("rosgraph_msgs/msg/Clock", "std_msgs/msg/String")
            stamps.setdefault(connection.topic, []).append(-1 if headerless else header_from_cdr(data)[0])
    counts = {topic: len(v) for topic, v in stamps.items()}
    # commands: what this test sent; latched extrinsic: once per bag; nothing else publishes plans here
    assert counts.pop(T.TWIST_CMD.name) == steps and counts.pop(T.GRIPPER_CMD.name) == 1
    assert counts.pop(T.CAMERA_EXTRINSICS.name) == 1
    assert T.SKILL_PLAN.name not in counts and T.SKILL_STATUS.name not in counts
    # sensors: every sample of the episode's sim-time window, at the declared rate, none twice, no gaps
    physics_dt_ns = round(1e9 / load_cell_config().robot.control.physics_hz)
    window_substeps = round((last_ns - first_ns) / physics_dt_ns)
    rates = declared_rates_hz(LOCKSTEP)
    problems = []
    for spec in recorded:
        if spec.name not in rates:
            continue
        period = int(np.ceil(round(1e9 / rates[spec.name]) / physics_dt_ns - 1e-6))  # in physics steps
        got = stamps.get(spec.name, [])
        expected = {window_substeps // period, -(-window_substeps // period)}
        if spec.name == T.CLOCK.name:
            expected = {steps}
        if len(got) not in expected:
            problems.append(f"{spec.name}: {len(got)} messages, expected {sorted(expected)}")
        if spec.name != T.CLOCK.name:
            diffs = {round(d / physics_dt_ns) for d in np.diff(got)}
            if got and (diffs - {period} or not first_ns < got[0] <= first_ns + period * physics_dt_ns + 1):
                problems.append(f"{spec.name}: stamps not one per {period} physics steps from the start")
    assert not problems, "\n".join(problems) + f"\n{closed.info}"
    assert counts[T.JOINT_STATES.name] == steps
    assert stamps[T.POLICY_VISUAL.name] == stamps[T.CAMERA_POINTS.name]
    assert stamps[T.POLICY_TACTILE.name] == stamps[T.pad_topics("left").points.name]


def test_cell_client_drives_gripper_and_tcp(lockstep: tuple[Launcher, Probe, Path]) -> None:
    from vtdp_ros.nodes.cell_client import CellClient

    _, probe, _ = lockstep
    cell = load_cell_config().robot
    client = CellClient(probe.node, probe.executor, 1.0 / cell.control.control_hz, cell.gripper.tcp_offset_from_tool0_m)
    assert client.wait_ready()
    assert client.step(np.zeros(7))
    assert client.spin_until(lambda: client.state.gripper_width_m is not None, 10)
    width0, p0 = client.state.gripper_width_m, client.state.tcp_position_m.copy()
    for _ in range(8):  # close 4 mm per step while moving 2 mm per step along tool x
        assert client.step(np.array([0.002, 0, 0, 0, 0, 0, -0.004]))
    for _ in range(8):
        assert client.step(np.zeros(7))
    # step() waits for the step's TCP pose; the gripper state is another topic and may still be queued
    # behind it on a loaded machine (CI once read the width of step 6 of 16 here), so drain it first
    target_m = width0 - 8 * 0.004
    client.spin_until(lambda: abs(client.state.gripper_width_m - target_m) < 0.003, 5.0)
    assert client.state.gripper_width_m == pytest.approx(target_m, abs=0.003)
    moved = client.state.tcp_position_m - p0
    expected = Rotation.from_quat(client.state.tcp_quat_xyzw).as_matrix() @ np.array([0.016, 0.0, 0.0])
    assert np.linalg.norm(moved - expected) < 0.003
    with pytest.raises(ValueError, match="7 finite"):
        client.step(np.array([np.nan] * 7))


def test_reset_to_a_task_builds_its_scene(lockstep: tuple[Launcher, Probe, Path]) -> None:
    """Last in this module: a reset restarts sim time, which the tests above must not see."""
    _, probe, _ = lockstep
    seen = len(probe.headers[T.CAMERA_POINTS.name])
    _reset(probe, "OS", 2)  # Object Stack: block and platform on the table
    assert probe.spin_until(lambda: len(probe.headers[T.CAMERA_POINTS.name]) > seen, 20)
    assert probe.spin_until(lambda: len(probe.headers[T.POLICY_VISUAL.name]) > 0, 20)
