"""Thin rclpy adapters, one file per node.

Importing this package sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (unless already set) before
any node module imports rclpy, so no node ever multicasts discovery beyond loopback.
"""

import os as _os

_os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
