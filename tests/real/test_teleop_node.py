"""teleop_node (its own process, real DDS) driven through a pipe on its stdin: keys -> TwistStamped and gripper
targets on the command topics safety_node reads, episode events for the recorder; the SpaceMouse without
pyspacemouse (or without a device) is one error line and exit 2."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from graph.harness import REPO, Probe
from ros_process_group import ProcessGroup
from scipy.spatial.transform import Rotation

from msgs_py import geometry, semantic
from msgs_py import topics as T
from vtdp_ros.nodes.real_cell_config import load_teleop
from vtdp_ros.nodes.teleop_node import base_to_tool0_twist

CFG = load_teleop()
DOWN = Rotation.from_rotvec([np.pi, 0, 0]).as_quat()  # tool pointing down, as at home


@pytest.fixture(scope="module")
def teleop(ros_domain: int) -> Iterator[tuple[Probe, subprocess.Popen]]:
    group = ProcessGroup()
    probe = Probe("teleop_probe")
    try:
        proc = group.start([sys.executable, "-m", "vtdp_ros.nodes.teleop_node", "--ros-args", "-p", "task:=pour"],
                           stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        for spec in (T.TWIST_CMD, T.GRIPPER_CMD, T.EPISODE_EVENTS):
            probe.listen(spec)
        tcp = probe.publisher(T.TCP_POSE, wait_for_subscribers_s=30)
        width = probe.publisher(T.GRIPPER_STATE)
        assert probe.spin_until(lambda: probe.node.count_subscribers(T.TCP_POSE.name) > 0, 10)
        probe.node.create_timer(0.05, lambda: (
            tcp.publish(geometry.pose_to_msg([0.45, 0.0, 0.25], DOWN, T.BASE_FRAME)),
            width.publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [0.05]))))
        assert probe.spin_until(lambda: probe.node.count_publishers(T.TWIST_CMD.name) > 0, 10)
        probe.spin_for(0.5)
        yield probe, proc
    finally:
        probe.close()
        group.kill_all()


def _keys(proc: subprocess.Popen, text: str) -> None:
    assert proc.stdin is not None
    proc.stdin.write(text.encode())
    proc.stdin.flush()


def test_base_frame_keys_become_tool0_twists() -> None:
    # tool pointing down: base +x = tool0 +x, base +z = tool0 -z; a yaw about base z turns about tool0 -z
    linear, angular = base_to_tool0_twist(np.array([0.05, 0, 0, 0, 0, 0]), DOWN, 0.15)
    np.testing.assert_allclose(linear, [0.05, 0, 0], atol=1e-12)
    linear, angular = base_to_tool0_twist(np.array([0, 0, 0.05, 0, 0, 0]), DOWN, 0.15)
    np.testing.assert_allclose(linear, [0, 0, -0.05], atol=1e-12)
    linear, angular = base_to_tool0_twist(np.array([0, 0, 0, 0, 0.3, 0]), DOWN, 0.15)  # pitch: TCP stays put
    np.testing.assert_allclose(angular, [0, -0.3, 0], atol=1e-12)
    np.testing.assert_allclose(linear + np.cross(angular, [0, 0, 0.15]), 0.0, atol=1e-12)


def test_a_key_moves_for_the_hold_time_then_stops(teleop: tuple[Probe, subprocess.Popen]) -> None:
    probe, proc = teleop
    probe.messages[T.TWIST_CMD.name].clear()
    sent = time.monotonic()
    _keys(proc, "w")
    assert probe.spin_until(lambda: len(probe.messages[T.TWIST_CMD.name]) >= 2
                            and not geometry.msg_to_twist(probe.messages[T.TWIST_CMD.name][-1])[0].any(), 5)
    twists = [geometry.msg_to_twist(m) for m in probe.messages[T.TWIST_CMD.name]]
    moving = [lin for lin, _ in twists if lin.any()]
    assert moving and all(np.allclose(lin, [CFG.linear_speed_m_s, 0, 0]) for lin in moving)
    assert probe.messages[T.TWIST_CMD.name][-1].header.frame_id == T.TOOL0_FRAME
    # at rate_hz for about key_hold_s (fewer on a loaded machine, never many more), then one stop
    assert 1 <= len(moving) <= CFG.key_hold_s * CFG.rate_hz + 2, len(moving)
    assert time.monotonic() - sent < 3.0
    probe.messages[T.TWIST_CMD.name].clear()
    _keys(proc, "r")  # up in base = -z in tool0 (pointing down)
    assert probe.spin_until(lambda: probe.messages[T.TWIST_CMD.name], 5)
    np.testing.assert_allclose(geometry.msg_to_twist(probe.messages[T.TWIST_CMD.name][0])[0],
                               [0, 0, -CFG.linear_speed_m_s], atol=1e-9)


def test_gripper_keys_step_from_the_measured_width(teleop: tuple[Probe, subprocess.Popen]) -> None:
    probe, proc = teleop
    _keys(proc, "c")
    assert probe.spin_until(lambda: probe.messages[T.GRIPPER_CMD.name], 5)
    msg = probe.messages[T.GRIPPER_CMD.name][-1]
    assert list(msg.name) == [T.GRIPPER_JOINT]
    assert msg.position[0] == pytest.approx(0.05 - CFG.gripper_step_m) and msg.effort[0] == CFG.gripper_force_n
    _keys(proc, "vv")
    assert probe.spin_until(lambda: probe.messages[T.GRIPPER_CMD.name][-1].position[0]
                            == pytest.approx(0.05 + CFG.gripper_step_m), 5)


def test_episode_keys_start_and_end_a_recorded_episode(teleop: tuple[Probe, subprocess.Popen]) -> None:
    probe, proc = teleop
    _keys(proc, "x")  # unknown key: ignored, no crash
    _keys(proc, "n")
    assert probe.spin_until(lambda: probe.messages[T.EPISODE_EVENTS.name], 5)
    _keys(proc, "m")
    assert probe.spin_until(lambda: len(probe.messages[T.EPISODE_EVENTS.name]) >= 2, 5)
    start, end = (semantic.decode(m, semantic.EpisodeEvent) for m in probe.messages[T.EPISODE_EVENTS.name][:2])
    assert (start.event, end.event) == ("start", "end") and start.episode_id == end.episode_id
    assert start.task == "pour" and start.episode_id.startswith("teleop_pour_") and end.success
    assert proc.poll() is None


def test_spacemouse_without_pyspacemouse_or_device_is_one_error_line(tmp_path, ros_domain: int) -> None:  # noqa: ANN001
    config = tmp_path / "real_cell.yaml"
    config.write_text((REPO / "config/real_cell.yaml").read_text().replace("device: keyboard", "device: spacemouse"))
    proc = subprocess.run([sys.executable, "-m", "vtdp_ros.nodes.teleop_node", "--ros-args", "-p",
                           f"config:={config}"], capture_output=True, text=True, timeout=60, cwd=REPO,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 2
    lines = [line for line in (proc.stdout + proc.stderr).splitlines()
             if line.strip() and not line.startswith("pybullet build")]
    assert len(lines) == 1 and ("pyspacemouse" in lines[0] or "SpaceMouse" in lines[0]), lines


def test_a_teleop_demo_is_recorded_through_safety_and_recorder(ros_domain: int, tmp_path) -> None:  # noqa: ANN001
    """teleop -> safety_node -> the (fake) driver's topic, and recorder_node writes the episode's bag."""
    from rosbags.rosbag2 import Reader

    group = ProcessGroup()
    probe = Probe("demo_probe")
    out_dir = tmp_path / "episodes"
    try:
        teleop = group.start([sys.executable, "-m", "vtdp_ros.nodes.teleop_node", "--ros-args", "-p", "task:=demo",
                              "-r", "__node:=teleop_demo"], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        group.start([sys.executable, "-m", "vtdp_ros.nodes.safety_node"], stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL)
        group.start([sys.executable, "-m", "vtdp_ros.nodes.recorder_node", "--ros-args", "-p", f"out_dir:={out_dir}",
                     "-p", "end_grace_s:=0.5"], stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL)
        probe.listen(T.EPISODE_EVENTS)
        probe.listen(T.SAFE_TWIST_CMD)
        pubs = {s.name: probe.node.create_publisher(s.msg_class, s.name, T.qos_profile(s.qos))
                for s in (T.TCP_POSE, T.GRIPPER_STATE, *[x for side in T.PAD_SIDES
                                                          for x in (T.pad_topics(side).contact,
                                                                    T.pad_topics(side).pose)])}

        def sensors() -> None:  # the cell at rest: what safety_node needs to let commands through
            pubs[T.TCP_POSE.name].publish(geometry.pose_to_msg([0.45, 0.0, 0.25], DOWN, T.BASE_FRAME))
            pubs[T.GRIPPER_STATE.name].publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [0.05]))
            for side in T.PAD_SIDES:
                pads = T.pad_topics(side)
                pubs[pads.pose.name].publish(geometry.pose_to_msg([0.45, 0.0, 0.25], DOWN, T.BASE_FRAME))
                pubs[pads.contact.name].publish(geometry.contact_to_wrench_msg(0.0, [0, 0], 0.0, T.pad_frame(side)))

        probe.node.create_timer(0.05, sensors)
        def readers(topic: str) -> set[str]:
            return {info.node_name for info in probe.node.get_subscriptions_info_by_topic(topic)}

        def writers(topic: str) -> set[str]:
            return {info.node_name for info in probe.node.get_publishers_info_by_topic(topic)}

        def ready() -> bool:
            # teleop's episode events must reach the recorder and the recorder's reach this probe: both ends of
            # both links are in the graph (a CI run on a loaded machine pressed "n" before the recorder matched)
            return ({"safety", "recorder"} <= readers(T.TWIST_CMD.name) and "recorder" in readers(T.EPISODE_EVENTS.name)
                    and "teleop_demo" in writers(T.TWIST_CMD.name)
                    and {"teleop_demo", "recorder"} <= writers(T.EPISODE_EVENTS.name))

        assert probe.spin_until(ready, 60)
        probe.spin_for(2.0)   # graph discovery is seen before the publishers have matched their subscribers

        def event(kind: str) -> semantic.EpisodeEvent | None:  # the newest of its kind
            for msg in reversed(probe.messages[T.EPISODE_EVENTS.name]):
                decoded = semantic.decode(msg, semantic.EpisodeEvent)
                if decoded.event == kind:
                    return decoded
            return None

        def seen() -> list[str]:  # for a failure's message: which events reached the probe
            return [semantic.decode(m, semantic.EpisodeEvent).event for m in probe.messages[T.EPISODE_EVENTS.name]]

        # Episode events are reliable but volatile: a start published before teleop's writer has matched the
        # recorder's reader is lost for the recorder, and no API shows whether two other nodes' endpoints matched
        # (clean-clone runs under xdist saw teleop's start reach this probe and never the recorder, 3 times). So the
        # test does what the operator does when the recorder does not acknowledge: press "n" again (teleop aborts
        # the unacknowledged episode and starts a new one); the episode checked below is the newest.
        for _ in range(4):
            _keys(teleop, "n")
            if probe.spin_until(lambda: event("recorder_opened") is not None, 15):
                break
        assert event("recorder_opened") is not None, seen()
        _keys(teleop, "w")
        probe.spin_for(0.6)
        _keys(teleop, "c")
        probe.spin_for(0.3)
        _keys(teleop, "m")
        opened = event("recorder_opened")

        def closed_event() -> semantic.EpisodeEvent | None:  # the close of the acknowledged episode, not an abort's
            closed = event("recorder_closed")
            return closed if closed is not None and closed.episode_id == opened.episode_id else None

        assert probe.spin_until(lambda: closed_event() is not None, 30), seen()
        closed = closed_event()
        assert closed.info["finished"], closed.info
        moved = [geometry.msg_to_twist(m)[0] for m in probe.messages[T.SAFE_TWIST_CMD.name]]
        assert any(np.allclose(v, [CFG.linear_speed_m_s, 0, 0]) for v in moved)  # through the gate, unchanged
        with Reader(Path(closed.info["path"])) as reader:
            counts: dict[str, int] = {}
            for connection, _, _ in reader.messages():
                counts[connection.topic] = counts.get(connection.topic, 0) + 1
        assert counts.get(T.TWIST_CMD.name, 0) >= 2 and counts.get(T.GRIPPER_CMD.name, 0) == 1, counts
    finally:
        probe.close()
        group.kill_all()
