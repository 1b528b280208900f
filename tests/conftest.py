"""Test-wide ROS environment: loopback discovery and a ROS_DOMAIN_ID leased for this test run.

Set at import time, before any test module imports rclpy, and inherited by every process the
tests start. ``ros_domain`` exposes the id; ``ros_processes`` starts subprocesses in their own
process groups and kills the groups on teardown.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from vtdp_ros.graph.ros_env import DomainLease, configure_ros_env  # noqa: E402

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
_LEASE = DomainLease()
os.environ["ROS_DOMAIN_ID"] = str(_LEASE.domain_id)
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))
configure_ros_env()


@pytest.fixture(scope="session")
def ros_domain() -> Iterator[int]:
    """The ROS_DOMAIN_ID of this test run (exclusive among concurrent runs on this machine)."""
    yield _LEASE.domain_id


class ProcessGroup:
    """Subprocesses started in their own sessions; :meth:`kill_all` ends their whole process groups."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, argv: list[str], **kwargs: object) -> subprocess.Popen:
        proc = subprocess.Popen(argv, cwd=REPO, start_new_session=True, **kwargs)  # type: ignore[call-overload]
        self.procs.append(proc)
        return proc

    def kill_all(self, grace_s: float = 5.0) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                _signal_group(proc, signal.SIGINT)
        for proc in self.procs:
            try:
                proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                pass
            _signal_group(proc, signal.SIGKILL)  # children left behind in the group go too
            proc.wait()


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass


@pytest.fixture
def ros_processes(ros_domain: int) -> Iterator[ProcessGroup]:
    """Start helper processes; all of them (and their children) are gone after the test."""
    group = ProcessGroup()
    yield group
    group.kill_all()


@pytest.fixture(scope="session", autouse=True)
def _release_domain() -> Iterator[None]:
    yield
    _LEASE.release()
