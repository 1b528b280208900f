"""ur_rtde_node over real DDS against a FAKE UR (tests/real/fake_rtde.py: the rtde_control / rtde_receive API;
there is no robot here). The node runs in this process (so the fake can be handed in), the probe in its own
rclpy context; the unreachable-robot case runs the real node process with the real ur-rtde classes.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from graph.harness import REPO, Probe
from rclpy.executors import SingleThreadedExecutor
from scipy.spatial.transform import Rotation

from msgs_py import geometry
from msgs_py import topics as T
from real.fake_rtde import FakeControl, FakeReceive, FakeUr, trip
from vtdp_ros.graph.config import load_safety
from vtdp_ros.nodes.real_cell_config import load_ur_rtde
from vtdp_ros.nodes.ur_rtde_node import RtdeLink, UrRtdeNode, tcp_force_to_tool0_wrench, tool0_twist_to_speedl

CFG = load_ur_rtde()
LIMITS = load_safety()


@pytest.fixture(scope="module")
def probe(ros_domain: int) -> Iterator[Probe]:
    probe = Probe("ur_probe")
    for spec in (T.JOINT_STATES, T.TCP_POSE, T.FT_WRENCH, T.ROBOT_STATUS, T.DIAGNOSTICS):
        probe.listen(spec)
    yield probe
    probe.close()


@pytest.fixture(scope="module")
def config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped config with state at 25 Hz: node and probe share this process's GIL, and 375 state messages a
    second through it starve the 125 Hz loop on a loaded machine (on the robot PC the node runs alone)."""
    path = tmp_path_factory.mktemp("ur") / "real_cell.yaml"
    text = (REPO / "config/real_cell.yaml").read_text()
    assert "state_publish_hz: 125 " in text
    path.write_text(text.replace("state_publish_hz: 125 ", "state_publish_hz: 25 "))
    return path


@pytest.fixture
def robot(probe: Probe, config: Path) -> Iterator[tuple[FakeUr, UrRtdeNode, object]]:
    ur = FakeUr()
    context = rclpy.Context()  # the node's own context: the probe is a separate DDS participant
    rclpy.init(context=context)
    node = UrRtdeNode(connect=lambda ip: RtdeLink(FakeControl(ur), FakeReceive(ur)), context=context,
                      config=str(config))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    probe.clear()
    twist = probe.node.create_publisher(T.SAFE_TWIST_CMD.msg_class, T.SAFE_TWIST_CMD.name,
                                        T.qos_profile(T.SAFE_TWIST_CMD.qos))
    assert probe.spin_until(lambda: twist.get_subscription_count() > 0, 10)
    probe.spin_for(0.3)
    try:
        yield ur, node, twist
    finally:
        node.close()
        executor.shutdown()
        thread.join(timeout=5)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        probe.node.destroy_publisher(twist)


def _stream(probe: Probe, twist, linear, angular=(0, 0, 0), seconds: float = 0.6) -> None:  # noqa: ANN001
    """Publish a twist at 20 Hz (as the executor does) for ``seconds``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        twist.publish(geometry.twist_to_msg(linear, angular, T.TOOL0_FRAME))
        probe.spin_for(0.05)


def _statuses(probe: Probe) -> list[dict]:
    return [json.loads(m.data) for m in probe.messages[T.ROBOT_STATUS.name]]


def _diag(probe: Probe, text: str) -> bool:
    return any(text in s.message and s.level == DiagnosticStatus.ERROR
               for d in probe.messages[T.DIAGNOSTICS.name] for s in d.status)


def test_conversions_match_the_urs_conventions() -> None:
    rotvec = np.array([np.pi, 0.0, 0.0])  # tool pointing down: tool0 z = base -z, tool0 y = base -y
    xd = tool0_twist_to_speedl(np.array([0, 0, 0.1]), np.zeros(3), rotvec, 0.15)
    np.testing.assert_allclose(xd, [0, 0, -0.1, 0, 0, 0], atol=1e-12)
    xd = tool0_twist_to_speedl(np.zeros(3), np.array([0.0, 0.0, 1.0]), rotvec, 0.15)  # about tool0 z: TCP on axis
    np.testing.assert_allclose(xd, [0, 0, 0, 0, 0, -1.0], atol=1e-12)
    force, torque = tcp_force_to_tool0_wrench(np.array([0, 1.0, 0, 0, 0, 0]), rotvec, 0.15)
    np.testing.assert_allclose(force, [0, -1.0, 0], atol=1e-12)
    np.testing.assert_allclose(torque, np.cross([0, 0, 0.15], [0, -1.0, 0]), atol=1e-12)


def test_streams_speedl_at_the_control_rate_and_publishes_state(probe: Probe, robot) -> None:  # noqa: ANN001
    ur, node, twist = robot
    assert ur.tcp_offset == list(CFG.tcp_offset) and ur.watchdog_hz == CFG.watchdog_min_hz
    start = ur.tcp_pose[:3].copy()
    _stream(probe, twist, [0.0, 0.0, 0.05], seconds=1.2)  # 5 cm/s along tool0 z = down in base
    calls = [t for t, _ in ur.speedl]
    window = [t for t in calls if t > calls[-1] - 1.0]
    load_per_core = os.getloadavg()[0] / (os.cpu_count() or 1)
    print(f"speedL rate over the last second: {len(window)} Hz (configured {CFG.control_hz:g}; "
          f"load average per core {load_per_core:.1f})")
    # loose: a shared 2-core machine starves the thread at times (a loop paced at 20 Hz, say, fails this); on an
    # overloaded one (load per core > 2, measured 25 Hz at 10) only a running stream is required
    assert len(window) > (0.4 * CFG.control_hz if load_per_core < 2.0 else 10)
    assert all(np.allclose(xd, [0, 0, -0.05, 0, 0, 0]) for _, xd in ur.speedl)
    assert ur.tcp_pose[2] < start[2] - 0.02  # the fake arm went down
    assert ur.kicks > 0
    assert probe.spin_until(lambda: len(probe.messages[T.TCP_POSE.name]) > 10, 5)
    position, quat = geometry.msg_to_pose(probe.messages[T.TCP_POSE.name][-1])
    assert probe.messages[T.TCP_POSE.name][-1].header.frame_id == T.BASE_FRAME
    assert abs(position[2] - ur.tcp_pose[2]) < 0.01
    np.testing.assert_allclose(Rotation.from_quat(quat).as_rotvec(), ur.tcp_pose[3:], atol=1e-3)
    joints = probe.messages[T.JOINT_STATES.name][-1]
    assert list(joints.name) == list(T.UR_JOINT_NAMES)
    np.testing.assert_allclose(joints.position, ur.q)
    assert probe.messages[T.FT_WRENCH.name][-1].header.frame_id == T.TOOL0_FRAME


def test_a_stale_command_stops_the_stream(probe: Probe, robot) -> None:  # noqa: ANN001
    ur, node, twist = robot
    _stream(probe, twist, [0.02, 0, 0], seconds=0.4)
    assert node.streaming and ur.speedl
    last_sent = time.monotonic()
    probe.spin_for(LIMITS.stale_command_ms / 1000.0 + 0.3)
    assert ur.stops >= 1 and not node.streaming
    late = [t for t, _ in ur.speedl if t > last_sent + LIMITS.stale_command_ms / 1000.0 + 0.05]
    assert not late, f"{len(late)} speedL calls after the command went stale"


def test_speeds_are_bounded_again_in_the_driver(probe: Probe, robot) -> None:  # noqa: ANN001
    ur, _, twist = robot
    _stream(probe, twist, [1.0, 0, 0], [0, 0, 0], seconds=0.4)
    assert ur.speedl
    assert max(np.linalg.norm(xd[:3]) for _, xd in ur.speedl) <= LIMITS.max_linear_speed_m_s + 1e-9


def test_protective_stop_is_reported_and_not_resumed_by_an_old_command(probe: Probe, robot) -> None:  # noqa: ANN001
    ur, node, twist = robot
    _stream(probe, twist, [0.02, 0, 0], seconds=0.3)
    trip(ur, 3)  # PROTECTIVE_STOP
    tripped = time.monotonic()
    assert probe.spin_until(lambda: _diag(probe, "PROTECTIVE_STOP"), 5)
    assert probe.spin_until(lambda: any(s["safety_mode_name"] == "PROTECTIVE_STOP" for s in _statuses(probe)), 5)
    _stream(probe, twist, [0.02, 0, 0], seconds=0.3)  # commands during the stop: none is executed
    assert not [t for t, _ in ur.speedl if t > tripped + 0.05]
    _stream(probe, twist, [0.02, 0, 0], seconds=0.1)  # still commanding while the operator clears the stop
    cleared = time.monotonic()
    ur.safety_mode = 1  # the operator cleared it on the pendant
    probe.spin_for(0.2)
    assert not [t for t, _ in ur.speedl if t > cleared]  # the commands came before the clearance: not resumed
    _stream(probe, twist, [0.02, 0, 0], seconds=0.3)  # a new command moves again, the script re-uploaded
    assert [t for t, _ in ur.speedl if t > cleared] and ur.reuploads == 1
    trip(ur, 7)  # ROBOT_EMERGENCY_STOP
    assert probe.spin_until(lambda: _diag(probe, "ROBOT_EMERGENCY_STOP"), 5)


def test_lost_connection_stops_motion_and_says_why(probe: Probe, robot) -> None:  # noqa: ANN001
    ur, node, twist = robot
    _stream(probe, twist, [0.02, 0, 0], seconds=0.3)
    ur.connected = False
    lost = time.monotonic()
    assert probe.spin_until(lambda: _diag(probe, "connection to the UR at"), 5)
    assert probe.spin_until(lambda: any(not s["connected"] for s in _statuses(probe)), 5)
    _stream(probe, twist, [0.02, 0, 0], seconds=0.3)
    assert not [t for t, _ in ur.speedl if t > lost + 0.05] and not node.streaming


def test_unreachable_robot_is_one_error_line_and_exit_2(tmp_path, ros_domain: int) -> None:  # noqa: ANN001
    config = tmp_path / "real_cell.yaml"
    config.write_text((REPO / "config/real_cell.yaml").read_text().replace("robot_ip: 192.168.1.10",
                                                                          "robot_ip: 127.0.0.1"))
    proc = subprocess.run([sys.executable, "-m", "vtdp_ros.nodes.ur_rtde_node", "--ros-args", "-p",
                           f"config:={config}"], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = [line for line in (proc.stdout + proc.stderr).splitlines()
             if line.strip() and not line.startswith("pybullet build")]
    assert len(lines) == 1 and "cannot connect to the UR at 127.0.0.1" in lines[0], lines


@pytest.mark.parametrize(("old", "new", "named"), [
    ("robot_ip: 192.168.1.10", "robot_ip: ''", "ur_rtde.robot_ip"),
    ("tcp_offset: [0.0, 0.0, 0.150, 0.0, 0.0, 0.0]", "tcp_offset: [0.0, 0.0, .nan, 0.0, 0.0, 0.0]", "tcp_offset"),
    ("tcp_offset: [0.0, 0.0, 0.150, 0.0, 0.0, 0.0]", "tcp_offset: [0.01, 0.0, 0.150, 0.0, 0.0, 0.0]",
     "ur_rtde.tcp_offset: only a z offset"),
    ("control_hz: 125 ", "control_hz: 0 ", "ur_rtde.control_hz"),
    ("watchdog_min_hz: 10 ", "watchdog_min_hz: fast ", "ur_rtde.watchdog_min_hz"),
])
def test_bad_ur_settings_name_the_key(tmp_path: Path, old: str, new: str, named: str) -> None:
    from sim_bridge.validation import ConfigError

    text = (REPO / "config/real_cell.yaml").read_text()
    assert old in text
    bad = tmp_path / "real_cell.yaml"
    bad.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError, match=named.replace(".", r"\.")) as error:
        load_ur_rtde(bad)
    assert str(error.value).startswith("real_cell.yaml")


def test_the_fake_speaks_the_real_ur_rtde_api() -> None:
    """Every method the node calls exists on the real classes with the fake's parameter names."""
    import inspect
    import re

    import rtde_control
    import rtde_receive

    from vtdp_ros.nodes.ur_rtde_node import RtdeControl, RtdeReceive

    pairs = ((RtdeControl, rtde_control.RTDEControlInterface, FakeControl),
             (RtdeReceive, rtde_receive.RTDEReceiveInterface, FakeReceive))
    for protocol, real, fake in pairs:
        used = [n for n in vars(protocol) if not n.startswith("_")]
        assert used
        for name in used:
            # pybind11 signature line: "name(self: ..., xd: list[float], acceleration: float = 0.25) -> bool"
            doc = getattr(real, name).__doc__.strip().splitlines()[0]
            args = re.match(rf"{name}\((.*)\) ->", doc).group(1).split(",")
            real_params = [p.split(":")[0].strip() for p in args][1:]
            fake_params = list(inspect.signature(getattr(fake, name)).parameters)[1:]
            real_params = [p for p in real_params if p]
            if real_params and real_params[0].startswith("arg"):  # unnamed in the binding: count only
                assert len(fake_params) == len(real_params), (name, fake_params, real_params)
            else:
                assert fake_params == real_params, (name, fake_params, real_params)
