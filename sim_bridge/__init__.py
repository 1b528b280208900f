"""PyBullet cell: UR5 + tactile gripper + D415, tasks, skill envs. Imports no rclpy."""

import os
import sys


def _import_pybullet_quietly() -> None:
    """PyBullet prints a build banner on stdout at import (from C); send it to stderr instead, so
    that `vtdp ... --json` keeps stdout machine-readable."""
    if "pybullet" in sys.modules:
        return
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):  # no real stdout (e.g. captured): nothing to protect
        import pybullet  # noqa: F401
        return
    try:
        os.dup2(2, 1)
        import pybullet  # noqa: F401
    finally:
        os.dup2(saved, 1)
        os.close(saved)


_import_pybullet_quietly()
