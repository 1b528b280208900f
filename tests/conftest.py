"""Test-wide ROS environment: loopback discovery and a ROS_DOMAIN_ID leased for this test run.

Set at import time, before any test module imports rclpy, and inherited by every process the
tests start. ``ros_domain`` exposes the id; ``ros_processes`` starts subprocesses in their own
process groups and kills the groups on teardown.
"""

from __future__ import annotations

import os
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


# ProcessGroup lives in its own module: test files import it from there (``from conftest import`` picks up
# whichever conftest.py pytest imported last, e.g. tests/planner's, and fails in a whole-suite run)
from ros_process_group import ProcessGroup  # noqa: E402, F401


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
