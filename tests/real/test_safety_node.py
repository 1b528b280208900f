"""safety_node over real DDS (its own process): commands that violate a limit never reach the driver.

The test plays the sensors (TCP pose, gripper width, pad wrenches and poses) and a fake driver that counts what
arrives on safety_node's output; command sources publish on the ordinary command topics.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from graph.harness import REPO, Probe
from ros_process_group import ProcessGroup
from scipy.spatial.transform import Rotation

from msgs_py import geometry
from msgs_py import topics as T
from sim_bridge.assets import PAD_ROTATIONS
from vtdp_ros.graph.config import load_safety, load_workspace

LIMITS = load_safety()
BOX = load_workspace()
EPS = 1e-6


class Cell:
    """Sensor publishers driven by the probe's timer; the state they publish is mutable."""

    def __init__(self, probe: Probe) -> None:
        self.probe = probe
        self.tcp_m = np.array([0.45, 0.0, 0.25])
        self.width_m = 0.06
        self.force_n = {"left": 0.0, "right": 0.0}
        self.publishing = False
        self.pubs = {s.name: probe.node.create_publisher(s.msg_class, s.name, T.qos_profile(s.qos))
                     for s in (T.TCP_POSE, T.GRIPPER_STATE, *[x for side in T.PAD_SIDES
                                                               for x in (T.pad_topics(side).contact,
                                                                         T.pad_topics(side).pose)])}
        probe.node.create_timer(0.02, self._publish)

    def _publish(self) -> None:
        if not self.publishing:
            return
        self.pubs[T.TCP_POSE.name].publish(geometry.pose_to_msg(self.tcp_m, [0, 0, 0, 1], T.BASE_FRAME))
        self.pubs[T.GRIPPER_STATE.name].publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [self.width_m]))
        for side in T.PAD_SIDES:
            pads = T.pad_topics(side)
            quat = Rotation.from_matrix(PAD_ROTATIONS[side]).as_quat()  # tool0 aligned with base: pad in base
            self.pubs[pads.pose.name].publish(geometry.pose_to_msg(self.tcp_m, quat, T.BASE_FRAME))
            self.pubs[pads.contact.name].publish(
                geometry.contact_to_wrench_msg(self.force_n[side], [0.0, 0.0], 0.0, T.pad_frame(side)))


@pytest.fixture(scope="module")
def gate(ros_domain: int) -> Iterator[tuple[Probe, Cell, subprocess.Popen]]:
    group = ProcessGroup()
    probe = Probe("safety_probe")
    try:
        proc = group.start([sys.executable, "-m", "vtdp_ros.nodes.safety_node"], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
        probe.listen(T.SAFE_TWIST_CMD)
        probe.listen(T.SAFE_GRIPPER_CMD)
        probe.listen(T.DIAGNOSTICS)
        cell = Cell(probe)
        twist_pub = probe.publisher(T.TWIST_CMD, wait_for_subscribers_s=30)
        assert twist_pub.get_subscription_count() > 0, "safety_node never subscribed"
        yield probe, cell, proc
    finally:
        probe.close()
        group.kill_all()


def _send(probe: Probe, linear: list[float], angular: list[float] = (0, 0, 0), frame: str = T.TOOL0_FRAME,
          expect: int = 1) -> list[tuple[np.ndarray, np.ndarray]]:
    """Publish one twist; return every twist that reached the driver until ``expect`` more arrived."""
    pub = _pub(probe, T.TWIST_CMD)
    before = len(probe.messages[T.SAFE_TWIST_CMD.name])
    msg = geometry.twist_to_msg([0, 0, 0], [0, 0, 0], frame)
    msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = (float(v) for v in linear)
    msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z = (float(v) for v in angular)
    pub.publish(msg)
    assert probe.spin_until(lambda: len(probe.messages[T.SAFE_TWIST_CMD.name]) >= before + expect, 10)
    return [geometry.msg_to_twist(m) for m in probe.messages[T.SAFE_TWIST_CMD.name][before:]]


_PUBS: dict[str, object] = {}


def _pub(probe: Probe, spec: T.TopicSpec):  # noqa: ANN202
    if spec.name not in _PUBS:
        _PUBS[spec.name] = probe.publisher(spec)
    return _PUBS[spec.name]


def _fresh(probe: Probe, cell: Cell) -> None:
    cell.publishing = True
    probe.spin_for(0.3)  # a few sensor samples through


def test_stale_sensors_stop_every_command(gate: tuple[Probe, Cell, subprocess.Popen]) -> None:
    probe, cell, _ = gate
    cell.publishing = False
    probe.spin_for(LIMITS.stale_sensor_ms / 1000.0 + 0.1)
    (linear, angular), = _send(probe, [0.05, 0, 0], [0, 0, 0.2])
    assert not linear.any() and not angular.any()
    before = len(probe.messages[T.SAFE_GRIPPER_CMD.name])
    _pub(probe, T.GRIPPER_CMD).publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [0.0]))
    probe.spin_for(0.5)
    assert len(probe.messages[T.SAFE_GRIPPER_CMD.name]) == before  # the gripper keeps its last target
    assert probe.spin_until(lambda: any("stale_sensor" in s.message and s.level == DiagnosticStatus.ERROR
                                        for d in probe.messages[T.DIAGNOSTICS.name] for s in d.status), 5)


def test_commands_within_limits_pass_unchanged(gate: tuple[Probe, Cell, subprocess.Popen]) -> None:
    probe, cell, _ = gate
    _fresh(probe, cell)
    (linear, angular), = _send(probe, [0.05, -0.02, 0.01], [0.1, 0, -0.2])
    np.testing.assert_allclose(linear, [0.05, -0.02, 0.01], atol=1e-9)
    np.testing.assert_allclose(angular, [0.1, 0, -0.2], atol=1e-9)


def test_violating_commands_never_reach_the_driver(gate: tuple[Probe, Cell, subprocess.Popen]) -> None:
    probe, cell, _ = gate
    _fresh(probe, cell)
    probe.messages[T.SAFE_TWIST_CMD.name].clear()
    sent = [([1.0, 0, 0], [0, 0, 0]), ([0, 0, 0], [0, 0, 5.0]), ([0.3, 0.3, 0.3], [2, 2, 2]),
            ([float("nan"), 0, 0], [0, 0, 0]), ([0, 0, 1e9], [0, 0, 0])]
    arrived = [t for lin, ang in sent for t in _send(probe, lin, ang)]
    wrong_frame = _send(probe, [0.05, 0, 0], frame="base")  # a twist in another frame is a stop
    assert not wrong_frame[0][0].any()
    offset = np.array([0, 0, 0.150])
    for linear, angular in arrived:
        v_tcp = linear + np.cross(angular, offset)  # the bound is on the TCP's velocity
        assert np.linalg.norm(v_tcp) <= LIMITS.max_linear_speed_m_s + EPS
        assert np.linalg.norm(angular) <= LIMITS.max_angular_speed_rad_s + EPS
    assert len(arrived) == len(sent)  # each one arrived bounded, none passed as sent
    nan_stop = arrived[3]
    assert not nan_stop[0].any() and not nan_stop[1].any()


def test_contact_over_the_limit_blocks_motion_into_it_and_closing(gate: tuple[Probe, Cell, subprocess.Popen]) -> None:
    probe, cell, _ = gate
    _fresh(probe, cell)
    cell.force_n["left"] = LIMITS.max_pad_normal_force_n + 10.0
    probe.spin_for(0.2)
    normal = PAD_ROTATIONS["left"][:, 2]  # the left gel's outward normal in tool0 (= base here)
    (linear, _), = _send(probe, list(0.05 * normal))
    assert abs(float(linear @ normal)) < 1e-9  # into the contact: removed
    (linear, _), = _send(probe, list(-0.05 * normal))
    np.testing.assert_allclose(linear, -0.05 * normal, atol=1e-9)  # away from it: allowed
    before = len(probe.messages[T.SAFE_GRIPPER_CMD.name])
    _pub(probe, T.GRIPPER_CMD).publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [0.01], effort=[80.0]))
    assert probe.spin_until(lambda: len(probe.messages[T.SAFE_GRIPPER_CMD.name]) > before, 10)
    held = probe.messages[T.SAFE_GRIPPER_CMD.name][-1]
    assert held.position[0] == pytest.approx(cell.width_m)  # no target sent yet: no closing past the measured width
    assert held.effort[0] <= LIMITS.max_pad_normal_force_n + EPS
    cell.force_n["left"] = 0.0
    probe.spin_for(0.2)
    _pub(probe, T.GRIPPER_CMD).publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [0.01]))
    assert probe.spin_until(lambda: probe.messages[T.SAFE_GRIPPER_CMD.name][-1].position[0] == pytest.approx(0.01), 10)
    # squeezing (target 0.01 below the measured 0.06) builds force past the limit: no further closing, the
    # target stays at the last one sent (not opened up to the measured width, which would drop the object)
    cell.force_n["right"] = LIMITS.max_pad_normal_force_n + 5.0
    probe.spin_for(0.2)
    before = len(probe.messages[T.SAFE_GRIPPER_CMD.name])
    _pub(probe, T.GRIPPER_CMD).publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [0.0]))
    assert probe.spin_until(lambda: len(probe.messages[T.SAFE_GRIPPER_CMD.name]) > before, 10)
    assert probe.messages[T.SAFE_GRIPPER_CMD.name][-1].position[0] == pytest.approx(0.01)
    _pub(probe, T.GRIPPER_CMD).publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [0.08]))  # opening: allowed
    assert probe.spin_until(lambda: probe.messages[T.SAFE_GRIPPER_CMD.name][-1].position[0] == pytest.approx(0.08), 10)
    cell.force_n["right"] = 0.0
    probe.spin_for(0.2)


def test_workspace_bound_removes_motion_out_of_the_box(gate: tuple[Probe, Cell, subprocess.Popen]) -> None:
    probe, cell, _ = gate
    _fresh(probe, cell)
    cell.tcp_m = np.array([0.45, 0.0, BOX.tcp_min_m[2] + 0.002])  # 2 mm above the floor of the box
    probe.spin_for(0.2)
    (linear, _), = _send(probe, [0.02, 0.0, -0.05])  # down and forward (tool0 aligned with base)
    assert linear[2] == pytest.approx(0.0, abs=1e-9) and linear[0] == pytest.approx(0.02)
    (linear, _), = _send(probe, [0.0, 0.0, 0.05])  # back up: allowed
    assert linear[2] == pytest.approx(0.05)
    cell.tcp_m = np.array([0.45, 0.0, 0.25])


def test_a_stale_command_is_followed_by_a_stop(gate: tuple[Probe, Cell, subprocess.Popen]) -> None:
    probe, cell, _ = gate
    _fresh(probe, cell)
    arrived = _send(probe, [0.03, 0, 0], expect=2)  # the command, then the stop the gate sends by itself
    assert arrived[0][0][0] == pytest.approx(0.03)
    assert not arrived[1][0].any() and not arrived[1][1].any()


def test_bad_safety_config_is_one_error_line_and_exit_2(tmp_path, ros_domain: int) -> None:  # noqa: ANN001
    bad = tmp_path / "safety.yaml"
    bad.write_text((REPO / "config/safety.yaml").read_text().replace("tcp_max_m: [0.95", "tcp_max_m: [-0.95"))
    proc = subprocess.run([sys.executable, "-m", "vtdp_ros.nodes.safety_node", "--ros-args", "-p",
                           f"safety_config:={bad}"], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip() and not line.startswith("pybullet build")]
    assert len(lines) == 1 and "workspace.tcp_max_m" in lines[0], proc.stderr


def test_both_graphs_put_safety_node_before_the_driver() -> None:
    from vtdp_ros.graph.config import load_graph

    for name in ("sim", "real"):
        graph = load_graph(f"config/graphs/{name}.yaml")
        assert "safety_node" in [p.node for p in graph.processes], name
        assert graph.parameters["safety"]["safety_config"] == "config/safety.yaml"
    sim_cell = next(p for p in load_graph("config/graphs/sim.yaml").processes if p.node == "sim_cell_node")
    remaps = {a for a in sim_cell.args if ":=" in a}
    assert remaps == {f"{T.TWIST_CMD.name}:={T.SAFE_TWIST_CMD.name}",
                      f"{T.GRIPPER_CMD.name}:={T.SAFE_GRIPPER_CMD.name}"}


def test_gate_workspace_bound_with_the_tool_pointing_down() -> None:
    """The box is in base: with the tool pointing down, tool0 +z is base -z (ROS-free CommandGate)."""
    from vtdp_ros.nodes.safety_node import CommandGate

    gate = CommandGate(LIMITS, BOX, tcp_offset_m=0.15, width_max_m=0.085)
    down = Rotation.from_rotvec([np.pi, 0, 0]).as_quat()
    gate.tcp = (np.array([0.45, 0.0, BOX.tcp_min_m[2] + 0.001]), down)
    gate.width_m = 0.05
    for side in T.PAD_SIDES:
        gate.pad_force_n[side] = 0.0
        gate.pad_quat[side] = down
    for name in gate.sensors:
        gate.seen(name, 100.0)
    verdict = gate.twist(np.array([0.0, 0.0, 0.05]), np.zeros(3), 100.0)  # tool0 +z: down, out of the box
    np.testing.assert_allclose(verdict.linear_mps, 0.0, atol=1e-12)
    assert verdict.flags == ["workspace_z"]
    verdict = gate.twist(np.array([0.0, 0.0, -0.05]), np.zeros(3), 100.0)  # up: allowed
    np.testing.assert_allclose(verdict.linear_mps, [0, 0, -0.05])
    assert not verdict.flags
    # a rotation about tool0 y swings the TCP (150 mm below tool0) along base x, inside the box: untouched
    angular = np.array([0.0, 0.5, 0.0])
    verdict = gate.twist(np.zeros(3), angular, 100.0)
    np.testing.assert_allclose(verdict.angular_radps, angular)
    np.testing.assert_allclose(verdict.linear_mps, 0.0, atol=1e-12)
    assert not verdict.flags
    assert gate.stale_sensors(100.0 + LIMITS.stale_sensor_ms / 1000.0 + 0.01) == gate.sensors
