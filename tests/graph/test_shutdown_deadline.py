"""A node whose shutdown hangs (as a Fast DDS writer destructor deadlock does, GIL held) is ended by SIGALRM."""

import os
import signal
import subprocess
import sys
import time

from graph.harness import REPO

HANGING_NODE = """
import time, rclpy
from rclpy.node import Node
from vtdp_ros.nodes.common import spin_nodes
rclpy.init()
node = Node("hangs_on_close")
node.close = lambda: time.sleep(120)          # the shutdown never finishes on its own
node.create_timer(0.2, lambda: rclpy.try_shutdown())
spin_nodes([node])
"""


def test_a_hanging_shutdown_is_bounded(ros_domain: int) -> None:
    env = {**os.environ, "VTDP_SHUTDOWN_DEADLINE_S": "2"}
    started = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", HANGING_NODE], cwd=REPO, env=env, timeout=60,
                          capture_output=True, text=True)
    assert proc.returncode == -signal.SIGALRM, (proc.returncode, proc.stderr[-2000:])
    assert time.monotonic() - started < 30
