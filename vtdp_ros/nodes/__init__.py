"""Thin rclpy adapters, one file per node.

Importing this package sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (unless already set) before
any node module imports rclpy, so no node ever multicasts discovery beyond loopback. A node started
by a launcher (VTDP_LAUNCHER_PID set) arms its parent-death handling here, as early as possible
(vtdp_ros.graph.lifetime): it dies within seconds of its launcher, even after a kill -9 of it.
"""

import os as _os

from vtdp_ros.graph import lifetime as _lifetime

_os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
_lifetime.quiet_startup_signals()
_lifetime.die_with_launcher()
