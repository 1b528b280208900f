"""A FAKE UR controller behind the rtde_control / rtde_receive API (no robot exists on these machines).

Speaks the method names and signatures ur_rtde_node uses; integrates speedL into the TCP pose so the direction
of motion can be checked; can drop the connection or enter a safety mode (protective / emergency stop) on demand.
Like the real library, calls on a dropped link raise RuntimeError and isConnected() turns false.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from scipy.spatial.transform import Rotation


class FakeUr:
    def __init__(self, tcp_pose: list[float] | None = None) -> None:
        # home-like TCP: (0.45, 0, 0.25), pointing down (rx = pi)
        self.tcp_pose = np.array(tcp_pose or [0.45, 0.0, 0.25, np.pi, 0.0, 0.0], float)
        self.q = np.array([2.9, -1.69, 1.76, -1.64, -1.57, -1.82])
        self.force = np.zeros(6)
        self.safety_mode = 1
        self.connected = True
        self.program_running = True
        self.tcp_offset: list[float] | None = None
        self.watchdog_hz: float | None = None
        self.calls: list[tuple[str, tuple]] = []
        self.speedl: list[tuple[float, list[float]]] = []  # (monotonic time, xd)
        self.stops = 0
        self.reuploads = 0
        self.kicks = 0
        self._velocity = np.zeros(6)
        self._last_s = time.monotonic()
        self.lock = threading.Lock()

    def _check(self) -> None:
        if not self.connected:
            raise RuntimeError("RTDE control script is not running!")  # what ur-rtde raises on a dead link

    def _integrate(self) -> None:
        now = time.monotonic()
        dt, self._last_s = now - self._last_s, now
        self.tcp_pose[:3] += self._velocity[:3] * dt
        rotation = Rotation.from_rotvec(self._velocity[3:] * dt) * Rotation.from_rotvec(self.tcp_pose[3:])
        self.tcp_pose[3:] = rotation.as_rotvec()


class FakeControl:
    """rtde_control.RTDEControlInterface's methods used by ur_rtde_node."""

    def __init__(self, ur: FakeUr) -> None:
        self.ur = ur

    def setTcp(self, tcp_offset: list[float]) -> bool:  # noqa: N802
        self.ur._check()
        self.ur.tcp_offset = list(tcp_offset)
        return True

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:  # noqa: N802
        self.ur.watchdog_hz = min_frequency
        return True

    def kickWatchdog(self) -> bool:  # noqa: N802
        self.ur._check()
        self.ur.kicks += 1
        return True

    def speedL(self, xd: list[float], acceleration: float = 0.25, time: float = 0.0) -> bool:  # noqa: A002, N802
        ur = self.ur
        ur._check()
        with ur.lock:
            ur._integrate()
            if ur.safety_mode in (1, 2) and ur.program_running:
                ur._velocity = np.asarray(xd, float)
            ur.speedl.append((_now(), list(xd)))
        return True

    def speedStop(self, a: float = 10.0) -> None:  # noqa: N802
        ur = self.ur
        ur._check()
        with ur.lock:
            ur._integrate()
            ur._velocity[:] = 0.0
            ur.stops += 1

    def isConnected(self) -> bool:  # noqa: N802
        return self.ur.connected

    def isProgramRunning(self) -> bool:  # noqa: N802
        self.ur._check()
        return self.ur.program_running

    def reuploadScript(self) -> bool:  # noqa: N802
        self.ur._check()
        self.ur.program_running = True
        self.ur.reuploads += 1
        return True

    def stopScript(self) -> None:  # noqa: N802
        self.ur._check()
        self.ur.program_running = False

    def disconnect(self) -> None:
        pass


class FakeReceive:
    """rtde_receive.RTDEReceiveInterface's methods used by ur_rtde_node."""

    def __init__(self, ur: FakeUr) -> None:
        self.ur = ur

    def _pose(self) -> list[float]:
        with self.ur.lock:
            self.ur._integrate()
            return self.ur.tcp_pose.tolist()

    def getActualQ(self) -> list[float]:  # noqa: N802
        self.ur._check()
        return self.ur.q.tolist()

    def getActualQd(self) -> list[float]:  # noqa: N802
        self.ur._check()
        return [0.0] * 6

    def getActualTCPPose(self) -> list[float]:  # noqa: N802
        self.ur._check()
        return self._pose()

    def getActualTCPForce(self) -> list[float]:  # noqa: N802
        self.ur._check()
        return self.ur.force.tolist()

    def getSafetyMode(self) -> int:  # noqa: N802
        self.ur._check()
        return self.ur.safety_mode

    def isConnected(self) -> bool:  # noqa: N802
        return self.ur.connected

    def disconnect(self) -> None:
        pass


def _now() -> float:
    return time.monotonic()


def trip(ur: FakeUr, mode: int) -> None:
    """The robot enters a safety mode (3 protective stop, 7 robot e-stop): it stops and the script ends."""
    with ur.lock:
        ur._integrate()
        ur._velocity[:] = 0.0
        ur.safety_mode = mode
        if mode not in (1, 2):
            ur.program_running = False
