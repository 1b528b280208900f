"""launch_scripts/real_graph.py without hardware: the non-driver nodes run, every missing driver topic
is named, Ctrl-C stops everything cleanly."""

from __future__ import annotations

import signal

from ros_process_group import ProcessGroup

from graph.harness import Launcher
from msgs_py import topics as T
from vtdp_ros.graph.config import load_graph


def test_real_graph_names_every_missing_driver_topic_and_stops_on_ctrl_c(ros_processes: ProcessGroup) -> None:
    config = load_graph("config/graphs/real.yaml")
    launcher = Launcher(
        ros_processes, "config/graphs/real.yaml", script="real_graph.py",
        extra_args=["--drivers", "vendor", "--startup-timeout-s", "4"],  # drivers started outside (none here)
    )
    drivers = [spec for group in config.driver_groups for spec in T.GROUPS[group]]
    for spec in drivers:
        assert launcher.wait_line(rf"\[graph\] MISSING {spec.name} \(", 60), (spec.name, launcher.lines[-30:])
    for process in config.processes:
        launcher.pid_of(process.name)
    assert not any("DIED" in line for line in launcher.lines)
    launcher.proc.send_signal(signal.SIGINT)
    assert launcher.proc.wait(timeout=30) == 0
    assert launcher.wait_line(r"\[graph\] SHUTDOWN SIGINT", 5)
