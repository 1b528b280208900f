"""The real-time sim graph over real DDS (config/graphs/sim.yaml, started by launch_scripts/sim_graph.py):
every contract topic publishes with its declared type and frame; malformed clouds are rejected
without crashing the merger; killing the camera process trips the merger's watchdog and the launcher
reports it. (Real-time rates are measured by `vtdp bench graph`; the sim-time rates are asserted in
test_sim_graph_lockstep.py, where they do not depend on the machine's load.)
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.serialization import deserialize_message
from ros_process_group import ProcessGroup

from graph.graph_expect import PUBLISHED_GROUPS, SIM
from graph.harness import Launcher, Probe
from msgs_py import pointcloud2
from msgs_py import topics as T
from msgs_py.stamps import header_from_cdr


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


def test_contract_topics_publish_with_declared_type_and_frame(realtime: tuple[Launcher, Probe]) -> None:
    _, probe = realtime
    specs = [s for g in PUBLISHED_GROUPS for s in T.GROUPS[g]]
    raw: dict[str, list[bytes]] = {s.name: [] for s in specs}
    for spec in specs:
        probe.node.create_subscription(
            spec.msg_class, spec.name, lambda data, n=spec.name: raw[n].append(data), T.qos_profile(spec.qos), raw=True
        )
    probe.spin_until(lambda: all(len(v) >= 3 or k == T.CAMERA_EXTRINSICS.name and v for k, v in raw.items()), 15)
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
        if spec.msg_type != "rosgraph_msgs/msg/Clock":
            frames = {header_from_cdr(data)[1] for data in samples}
            if frames != {spec.frame_id}:
                problems.append(f"{spec.name}: frames {frames}, contract '{spec.frame_id}'")
    assert not problems, "\n".join(problems)


def test_twists_move_the_arm_through_safety_node(realtime: tuple[Launcher, Probe]) -> None:
    """Command sources publish the ordinary twist topic; sim_robot only executes safety_node's output."""
    from msgs_py import geometry

    _, probe = realtime
    probe.listen(T.TCP_POSE)
    probe.listen(T.SAFE_TWIST_CMD)
    def safe_twist_publishers() -> set[str]:
        return {i.node_name for i in probe.node.get_publishers_info_by_topic(T.SAFE_TWIST_CMD.name)}

    def twist_subscribers() -> set[str]:
        return {i.node_name for i in probe.node.get_subscriptions_info_by_topic(T.TWIST_CMD.name)}

    def names_known(names: set[str]) -> bool:
        # an endpoint is discovered before its participant's node names arrive; until then rclpy reports the node
        # as _NODE_NAME_UNKNOWN_ (a clean-clone CI run read {'_NODE_NAME_UNKNOWN_'}; another an empty set)
        return bool(names) and not any("_NODE_NAME_UNKNOWN_" in n for n in names)

    probe.spin_until(lambda: names_known(safe_twist_publishers()) and names_known(twist_subscribers()), 15)
    assert safe_twist_publishers() == {"safety"}
    assert "sim_robot" not in twist_subscribers()
    twist = probe.publisher(T.TWIST_CMD)
    assert probe.spin_until(lambda: len(probe.messages[T.TCP_POSE.name]) > 3, 10)
    start = geometry.msg_to_pose(probe.messages[T.TCP_POSE.name][-1])[0]

    def moved_m() -> float:
        return float(np.linalg.norm(geometry.msg_to_pose(probe.messages[T.TCP_POSE.name][-1])[0] - start))

    # 3 cm/s along tool0 y at 20 Hz until the arm has moved 2 cm (1.5 s on an idle machine; a loaded one runs the
    # real-time sim behind the wall clock, so the time is bounded, not fixed)
    sent = time.monotonic()
    while moved_m() < 0.02 and time.monotonic() - sent < 8.0:
        twist.publish(geometry.twist_to_msg([0.0, 0.03, 0.0], [0.0, 0.0, 0.0], T.TOOL0_FRAME))
        probe.spin_for(0.05)
    elapsed_s = time.monotonic() - sent
    probe.spin_for(0.5)
    assert probe.messages[T.SAFE_TWIST_CMD.name] and moved_m() > 0.02, (moved_m(), elapsed_s)
    assert moved_m() < 0.03 * elapsed_s + 0.015, (moved_m(), elapsed_s)   # never faster than commanded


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

    def camera_levels() -> list[bytes]:
        return [status.level for array in probe.messages[T.DIAGNOSTICS.name] for status in array.status
                if status.name == "twin_merger: input camera"]

    def camera_stale() -> bool:
        return DiagnosticStatus.STALE in camera_levels()

    # the live camera first reports OK (a real-time camera on a loaded machine may miss its rate for a moment, so
    # one early STALE is no failure: CI saw one at load), then the kill must turn it STALE
    assert probe.spin_until(lambda: camera_levels()[-1:] == [DiagnosticStatus.OK], 15), camera_levels()
    probe.messages[T.DIAGNOSTICS.name].clear()
    launcher.kill_process("sim_cell")  # the process that hosts sim_depth_camera_node (one shared world)
    assert probe.spin_until(camera_stale, 10), "merger never reported the camera input STALE"
    died = launcher.wait_line(r"\[graph\] DIED (\S+) exit=(-?\d+)", 10)
    assert died and died.group(1) == "sim_cell" and died.group(2) == "-9", launcher.lines[-20:]
    assert launcher.proc.wait(timeout=30) == 1
    assert launcher.wait_line(r"\[graph\] SHUTDOWN required process died", 5)


def test_no_clock_is_published_where_stamps_are_wall_time(realtime: tuple[Launcher, Probe]) -> None:
    _, probe = realtime
    assert probe.node.get_publishers_info_by_topic(T.CLOCK.name) == []
