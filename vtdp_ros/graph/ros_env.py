"""Process environment for ROS 2: loopback-only discovery and a domain id of our own.

Call :func:`configure_ros_env` before ``rclpy.init`` (ideally before importing rclpy) in every
process that starts ROS. Without ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` Fast DDS multicasts
discovery to 239.255.0.1.
"""

from __future__ import annotations

import fcntl
import os
import random
from pathlib import Path

DEFAULT_DISCOVERY_RANGE = "LOCALHOST"
LOCK_DIR = Path("/tmp/vtdp_ros_domains")
DOMAIN_RANGE = (1, 100)


def configure_ros_env(overrides: dict[str, str] | None = None) -> dict[str, str]:
    """Apply ``overrides`` (from config) and default the discovery range to LOCALHOST.

    Returns the ROS variables now in effect.
    """
    for key, value in (overrides or {}).items():
        os.environ[key] = str(value)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", DEFAULT_DISCOVERY_RANGE)
    return {k: v for k, v in os.environ.items() if k.startswith("ROS_") or k.startswith("RMW_")}


class DomainLease:
    """An exclusive ROS_DOMAIN_ID for this process's lifetime, held by an flock under /tmp."""

    def __init__(self, seed: int | None = None) -> None:
        LOCK_DIR.mkdir(parents=True, exist_ok=True)
        candidates = list(range(DOMAIN_RANGE[0], DOMAIN_RANGE[1] + 1))
        random.Random(seed if seed is not None else os.getpid()).shuffle(candidates)
        for domain_id in candidates:
            handle = open(LOCK_DIR / f"{domain_id}.lock", "w")  # noqa: SIM115 - held for the lease
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                handle.close()
                continue
            handle.write(str(os.getpid()))
            handle.flush()
            self.domain_id, self._handle = domain_id, handle
            return
        raise RuntimeError(f"no free ROS domain id in {DOMAIN_RANGE}")

    def release(self) -> None:
        """Give the domain id back."""
        if not self._handle.closed:
            fcntl.flock(self._handle, fcntl.LOCK_UN)
            self._handle.close()
