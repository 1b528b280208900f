"""config/graphs/real.yaml's driver switch (vtdp_ros/graph/drivers.py) and real_graph.py --drivers/--viewer.

No hardware and no network: ours-mode drivers are pointed at 127.0.0.1 (a closed port), so they fail at once
with their one-line errors; the launcher must have started them, and vendor mode must start none."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from vtdp_ros.graph.config import GraphConfigError, load_graph
from vtdp_ros.graph.drivers import apply_drivers

REPO = Path(__file__).resolve().parents[2]
DRIVER_PROCESSES = {"ur_rtde": "ur_rtde_node", "realsense": "realsense_node"}


def test_modes_choose_the_driver_processes() -> None:
    config = load_graph("config/graphs/real.yaml")
    assert config.drivers.default == "ours"
    ours, vendor = apply_drivers(config, "ours"), apply_drivers(config, "vendor")
    assert {p.name: p.node for p in ours.processes if p.name in DRIVER_PROCESSES} == DRIVER_PROCESSES
    assert not {p.name for p in vendor.processes} & set(DRIVER_PROCESSES)
    assert [p.name for p in vendor.processes] == [p.name for p in config.processes]  # the rest runs in both
    assert apply_drivers(config).drivers_mode == "ours"
    assert {"safety", "twin_merger", "recorder"} <= {p.name for p in vendor.processes}


def _graph_with(tmp_path: Path, drivers: dict) -> Path:
    data = yaml.safe_load((REPO / "config/graphs/real.yaml").read_text())
    data["drivers"] = drivers
    path = tmp_path / "real_variant.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_remap_goes_on_the_process_command_line(tmp_path: Path) -> None:
    path = _graph_with(tmp_path, {"default": "vendor", "vendor": {
        "remap": {"twin_merger": {"/joint_states": "/ur5/joint_states", "/tcp_pose_broadcaster/pose": "/ur5/tcp"}}}})
    merger = next(p for p in apply_drivers(load_graph(path)).processes if p.name == "twin_merger")
    assert merger.args[-6:] == ["--ros-args", "-r", "/joint_states:=/ur5/joint_states", "-r",
                                "/tcp_pose_broadcaster/pose:=/ur5/tcp", "--"]


@pytest.mark.parametrize("drivers, says", [
    ({"default": "theirs"}, "drivers.default: expected one of"),
    ({"default": "ours", "vendor": {"remap": {"nobody": {"/a": "/b"}}}}, "no process named ['nobody']"),
    ({"default": "ours", "vendor": {"remap": {"safety": {"a": "/b"}}}}, "absolute topic names"),
    ({"default": "ours", "ours": {"processes": [{"name": "safety", "node": "safety_node"}]}}, "already in the graph"),
    ({"default": "ours", "ours": {"driver_groups": ["no_such_group"]}}, "unknown topic group"),
    ({"default": "ours", "vendr": {}}, "vendr"),
])
def test_bad_driver_switch_names_the_field(tmp_path: Path, drivers: dict, says: str) -> None:
    path = _graph_with(tmp_path, drivers)
    mode = "vendor" if "vendor" in drivers else None
    with pytest.raises(GraphConfigError) as error:
        apply_drivers(load_graph(path), mode)
    assert says in str(error.value)


def test_launcher_ours_starts_our_drivers_vendor_starts_none(tmp_path: Path, ros_processes) -> None:  # noqa: ANN001
    from graph.harness import Launcher

    cell = (REPO / "config/real_cell.yaml").read_text()
    local = re.sub(r"(robot_ip|host):\s*\S+", r"\1: 127.0.0.1", cell)  # never a real address from a test
    assert "192.168" not in local
    (tmp_path / "real_cell.yaml").write_text(local)
    ours = Launcher(ros_processes, "config/graphs/real.yaml", script="real_graph.py",
                    overrides=[f"ur_rtde.config={tmp_path / 'real_cell.yaml'}"],
                    extra_args=["--drivers", "ours", "--startup-timeout-s", "3"])
    assert ours.wait_line(r"\[graph\] DRIVERS ours", 60), ours.lines[-20:]
    for name in DRIVER_PROCESSES:
        ours.pid_of(name)
    # no robot at 127.0.0.1 and no D415: a required driver dies with its own error, and the graph stops
    assert ours.wait_line(r"\[graph\] DIED (ur_rtde|realsense) exit=2", 90), ours.lines[-30:]
    assert ours.proc.wait(timeout=60) == 1
    assert any("cannot connect to the UR at 127.0.0.1" in line or "realsense_node: error" in line
               for line in ours.lines), ours.lines[-30:]

    vendor = Launcher(ros_processes, "config/graphs/real.yaml", script="real_graph.py",
                      overrides=["viewer.port=0"],  # any free port: never clash with a viewer already running
                      extra_args=["--drivers", "vendor", "--viewer", "--startup-timeout-s", "3"])
    assert vendor.wait_line(r"\[graph\] DRIVERS vendor", 60), vendor.lines[-20:]
    assert vendor.wait_line(r"\[graph\] MISSING /joint_states \(", 60), vendor.lines[-20:]
    vendor.pid_of("viewer")
    assert not any(re.search(r"STARTED (ur_rtde|realsense) ", line) for line in vendor.lines)
    assert not any("DIED" in line for line in vendor.lines), vendor.lines[-20:]
