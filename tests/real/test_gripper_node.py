"""gripper_node (its own process, real DDS) against a FAKE Robotiq URCap socket (tests/real/fake_robotiq.py):
activation, width/force -> POS/FOR, the measured width on /gripper/joint_states, a lost socket, no socket."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from graph.harness import REPO, Probe
from ros_process_group import ProcessGroup

from msgs_py import geometry
from msgs_py import topics as T
from real.fake_robotiq import FakeUrcap
from vtdp_ros.nodes.gripper_node import force_to_register, position_to_width, width_to_position
from vtdp_ros.nodes.real_cell_config import load_gripper

CFG = load_gripper()
QUANTUM_M = CFG.width_max_m / abs(CFG.position_closed - CFG.position_open)


def _config(folder: Path, port: int) -> Path:
    text = (REPO / "config/real_cell.yaml").read_text()
    text = text.replace("  host: 192.168.1.10", "  host: 127.0.0.1").replace("port: 63352", f"port: {port}")
    text = text.replace("timeout_s: 1.0 ", "timeout_s: 0.5 ")
    path = folder / "real_cell.yaml"
    path.write_text(text)
    return path


def _start(group: ProcessGroup, config: Path) -> subprocess.Popen:
    return group.start([sys.executable, "-m", "vtdp_ros.nodes.gripper_node", "--ros-args", "-p", f"config:={config}"],
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.fixture(scope="module")
def cell(ros_domain: int, tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[FakeUrcap, Probe]]:
    fake = FakeUrcap()
    group = ProcessGroup()
    probe = Probe("gripper_probe")
    try:
        _start(group, _config(tmp_path_factory.mktemp("gripper"), fake.port))
        probe.listen(T.GRIPPER_STATE)
        probe.listen(T.DIAGNOSTICS)
        assert probe.spin_until(lambda: len(probe.messages[T.GRIPPER_STATE.name]) >= 3, 30), fake.lines[:10]
        yield fake, probe
    finally:
        probe.close()
        group.kill_all()
        fake.close()


def _width(probe: Probe) -> float:
    return float(probe.messages[T.GRIPPER_STATE.name][-1].position[0])


def test_register_maps() -> None:
    assert width_to_position(CFG.width_max_m, CFG) == CFG.position_open
    assert width_to_position(0.0, CFG) == CFG.position_closed
    assert abs(position_to_width(width_to_position(0.04, CFG), CFG) - 0.04) <= QUANTUM_M
    assert force_to_register(CFG.force_min_n, CFG) == 0 and force_to_register(CFG.force_max_n, CFG) == 255


def test_activates_and_publishes_the_measured_width(cell: tuple[FakeUrcap, Probe]) -> None:
    fake, probe = cell
    assert "SET ACT 1" in fake.lines and fake.regs["STA"] == 3 and fake.regs["GTO"] == 1
    msg = probe.messages[T.GRIPPER_STATE.name][-1]
    assert list(msg.name) == [T.GRIPPER_JOINT]
    assert abs(_width(probe) - position_to_width(fake.regs["POS"], CFG)) <= QUANTUM_M


def test_width_and_force_command_reach_the_registers(cell: tuple[FakeUrcap, Probe]) -> None:
    fake, probe = cell
    pub = probe.publisher(T.SAFE_GRIPPER_CMD)
    pub.publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [0.04], effort=[60.0]))
    assert probe.spin_until(lambda: abs(_width(probe) - 0.04) <= QUANTUM_M, 10), (_width(probe), fake.lines[-5:])
    assert fake.regs["PRE"] == width_to_position(0.04, CFG)
    assert fake.regs["FOR"] == force_to_register(60.0, CFG) == round((60 - 20) / 215 * 255)
    pub.publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [0.07]))  # no effort: the default force
    assert probe.spin_until(lambda: abs(_width(probe) - 0.07) <= QUANTUM_M, 10)
    assert fake.regs["FOR"] == force_to_register(CFG.default_force_n, CFG)
    # closing onto an object: the width stops where the fingers meet it
    fake.object_position = width_to_position(0.03, CFG)
    pub.publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [0.0]))
    assert probe.spin_until(lambda: abs(_width(probe) - 0.03) <= QUANTUM_M, 10)
    probe.spin_for(0.3)
    assert abs(_width(probe) - 0.03) <= QUANTUM_M
    fake.object_position = None


def test_lost_socket_is_an_error_on_diagnostics(cell: tuple[FakeUrcap, Probe]) -> None:
    fake, probe = cell
    fake.drop()
    assert probe.spin_until(lambda: any(s.level == DiagnosticStatus.ERROR and "connection lost" in s.message
                                        for d in probe.messages[T.DIAGNOSTICS.name] for s in d.status), 10)


def test_no_gripper_socket_is_one_error_line_and_exit_2(tmp_path: Path, ros_domain: int) -> None:
    fake = FakeUrcap()
    port = fake.port
    fake.close()  # nothing listens there now
    proc = subprocess.run([sys.executable, "-m", "vtdp_ros.nodes.gripper_node", "--ros-args", "-p",
                           f"config:={_config(tmp_path, port)}"], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 2
    lines = [line for line in (proc.stdout + proc.stderr).splitlines()
             if line.strip() and not line.startswith("pybullet build")]
    assert len(lines) == 1 and f"cannot connect to the Robotiq gripper socket at 127.0.0.1:{port}" in lines[0], lines


def test_a_gripper_that_never_answers_is_one_error_line_and_exit_2(tmp_path: Path, ros_domain: int) -> None:
    fake = FakeUrcap(answer=False)
    try:
        proc = subprocess.run([sys.executable, "-m", "vtdp_ros.nodes.gripper_node", "--ros-args", "-p",
                               f"config:={_config(tmp_path, fake.port)}"], capture_output=True, text=True, timeout=60,
                              cwd=REPO)
    finally:
        fake.close()
    assert proc.returncode == 2
    lines = [line for line in (proc.stdout + proc.stderr).splitlines()
             if line.strip() and not line.startswith("pybullet build")]
    assert len(lines) == 1 and "no answer to 'GET STA'" in lines[0], lines


@pytest.mark.parametrize(("old", "new", "named"), [
    ("port: 63352", "port: 70000", "gripper.port"),
    ("position_closed: 255", "position_closed: 0", "gripper.position_closed"),
    ("force_max_n: 235.0", "force_max_n: 10.0", "gripper.force_max_n"),
    ("  host: 192.168.1.10", "  host: 'my robot'", "gripper.host"),
])
def test_bad_gripper_settings_name_the_key(tmp_path: Path, old: str, new: str, named: str) -> None:
    from sim_bridge.validation import ConfigError

    text = (REPO / "config/real_cell.yaml").read_text()
    assert old in text
    bad = tmp_path / "real_cell.yaml"
    bad.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError, match=named.replace(".", r"\.")):
        load_gripper(bad)
