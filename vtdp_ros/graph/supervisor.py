"""Process supervision for the launch scripts (no ROS): start node processes in their own process
groups, notice deaths, shut everything down (SIGINT, then SIGKILL of the whole group). Each child
gets ``VTDP_LAUNCHER_PID`` (this process), so it dies with us even after a kill -9 of the launcher
(vtdp_ros.graph.lifetime)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from vtdp_ros.graph.config import REPO_ROOT, ProcessConfig
from vtdp_ros.graph.lifetime import LAUNCHER_PID_ENV


@dataclass
class Child:
    config: ProcessConfig
    proc: subprocess.Popen
    reported: bool = False


def node_command(config: ProcessConfig, params_file: Path) -> list[str]:
    """argv of a node process: the node module with our params file."""
    return [
        sys.executable,
        "-m",
        f"vtdp_ros.nodes.{config.node}",
        *config.args,
        "--ros-args",
        "--params-file",
        str(params_file),
    ]


class Supervisor:
    """Starts and watches the graph's processes."""

    def __init__(self, env: dict[str, str] | None = None) -> None:
        self.children: list[Child] = []
        self.env = dict(os.environ if env is None else env)
        paths = [str(REPO_ROOT), self.env.get("PYTHONPATH", "")]
        self.env["PYTHONPATH"] = os.pathsep.join(p for p in paths if p)
        self.env[LAUNCHER_PID_ENV] = str(os.getpid())

    def start(self, config: ProcessConfig, params_file: Path) -> Child:
        proc = subprocess.Popen(node_command(config, params_file), env=self.env, start_new_session=True)
        child = Child(config, proc)
        self.children.append(child)
        return child

    def newly_dead(self) -> list[Child]:
        """Children that exited since the last call."""
        dead = []
        for child in self.children:
            if not child.reported and child.proc.poll() is not None:
                child.reported = True
                dead.append(child)
        return dead

    def alive(self) -> list[Child]:
        return [c for c in self.children if c.proc.poll() is None]

    def shutdown(self, grace_s: float) -> None:
        """SIGINT every live process group, wait up to ``grace_s``, then SIGKILL the groups."""
        for child in self.alive():
            _killpg(child.proc.pid, signal.SIGINT)
        deadline = time.monotonic() + grace_s
        for child in self.children:
            try:
                child.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            _killpg(child.proc.pid, signal.SIGKILL)
            child.proc.wait()


def _killpg(pid: int, sig: int) -> None:
    try:
        os.killpg(pid, sig)
    except (ProcessLookupError, PermissionError):
        pass
