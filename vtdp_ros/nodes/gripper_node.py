"""gripper_node: a Robotiq 2F-85 on the UR's tool, through the Robotiq URCap's gripper socket (port 63352).

The URCap (running on the UR controller) serves an ASCII protocol, one request per line:
``SET ACT 1`` activate, ``SET GTO 1`` go to the requested position, ``SET POS <0-255>`` (0 = open), ``SET SPE
<0-255>`` speed, ``SET FOR <0-255>`` force, several in one line (``SET POS 120 SPE 170 FOR 0``); every SET is
answered ``ack``. ``GET POS|STA|OBJ|FLT`` are answered ``POS 117`` etc. (STA 3 = activated; OBJ 1/2 = stopped on
an object while opening/closing, 3 = at the requested position).

Our gripper command (SAFE_GRIPPER_CMD, safety_node's output: JointState ``gripper_width``, position = opening
width in m, effort = grip force in N, optional) becomes POS / FOR (linear maps between the calibrated endpoints in
config/real_cell.yaml ``gripper``); the measured POS is published as the width on /gripper/joint_states, as
sim_robot publishes it.

Failure behaviour: socket unreachable or no activation at start -> one error line, exit 2; the socket silent or
closed mid-run -> /diagnostics ERROR saying so (the gripper holds its last target by itself). There is no gripper
on the development machines: the tests run this node against a fake URCap server speaking the same protocol.
"""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
from rclpy.node import Node

from msgs_py import geometry
from msgs_py import topics as T
from msgs_py.errors import MessageFormatError
from vtdp_ros.nodes.common import (
    declare,
    diagnostics,
    diagnostics_publisher,
    now_ns,
    publisher,
    steady_timer,
    subscription,
)
from vtdp_ros.nodes.real_cell_config import DEFAULT_PATH, GripperConfig, load_gripper, positive_parameter

ACTIVATED = 3  # GET STA
OBJECT_STATES = {0: "moving", 1: "object while opening", 2: "object while closing", 3: "at target"}


class GripperConnectionError(OSError):
    """The URCap's gripper socket cannot be reached, does not answer, or the gripper does not activate."""


class RobotiqSocket:
    """Client of the URCap gripper socket (one request, one answer)."""

    def __init__(self, host: str, port: int, timeout_s: float) -> None:
        self.where = f"{host}:{port}"
        try:
            self.sock = socket.create_connection((host, port), timeout=timeout_s)
        except OSError as error:
            raise GripperConnectionError(
                f"cannot connect to the Robotiq gripper socket at {self.where}: {error.strerror or error}; check the "
                "UR's IP (config/real_cell.yaml gripper.host) and that the Robotiq URCap is installed and running"
            ) from None
        self.lock = threading.Lock()

    def request(self, line: str) -> str:
        with self.lock:
            try:
                self.sock.sendall((line + "\n").encode("ascii"))
                data = self.sock.recv(1024)
            except TimeoutError:
                raise GripperConnectionError(f"gripper socket {self.where}: no answer to {line!r}") from None
            except OSError as error:
                raise GripperConnectionError(f"gripper socket {self.where}: {error.strerror or error}") from None
        if not data:
            raise GripperConnectionError(f"gripper socket {self.where} closed by the controller")
        return data.decode("ascii", errors="replace").strip()

    def set(self, **values: int) -> None:
        line = "SET " + " ".join(f"{k.upper()} {int(v)}" for k, v in values.items())
        answer = self.request(line)
        if answer != "ack":
            raise GripperConnectionError(f"gripper socket {self.where}: {line!r} answered {answer!r}, expected 'ack'")

    def get(self, name: str) -> int:
        answer = self.request(f"GET {name}")
        parts = answer.split()
        if len(parts) != 2 or parts[0] != name or not parts[1].lstrip("-").isdigit():
            raise GripperConnectionError(f"gripper socket {self.where}: GET {name} answered {answer!r}")
        return int(parts[1])

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


def _fraction_to_register(fraction: float) -> int:
    return int(np.clip(round(fraction * 255.0), 0, 255))


def width_to_position(width_m: float, cfg: GripperConfig) -> int:
    """Opening width (m) -> POS register (linear between the calibrated open and closed registers)."""
    closed_fraction = 1.0 - float(np.clip(width_m / cfg.width_max_m, 0.0, 1.0))
    return int(np.clip(round(cfg.position_open + closed_fraction * (cfg.position_closed - cfg.position_open)), 0, 255))


def position_to_width(position: int, cfg: GripperConfig) -> float:
    closed_fraction = (position - cfg.position_open) / (cfg.position_closed - cfg.position_open)
    return float(np.clip(cfg.width_max_m * (1.0 - closed_fraction), 0.0, cfg.width_max_m))


def force_to_register(force_n: float, cfg: GripperConfig) -> int:
    return _fraction_to_register((force_n - cfg.force_min_n) / (cfg.force_max_n - cfg.force_min_n))


def speed_to_register(speed_m_s: float, cfg: GripperConfig) -> int:
    return _fraction_to_register((speed_m_s - cfg.speed_min_m_s) / (cfg.speed_max_m_s - cfg.speed_min_m_s))


class GripperNode(Node):
    def __init__(self) -> None:
        super().__init__("gripper")
        p = declare(self, {"config": DEFAULT_PATH, "diagnostics_period_s": 0.5})
        self.cfg = load_gripper(p["config"])
        self.link = RobotiqSocket(self.cfg.host, self.cfg.port, self.cfg.timeout_s)
        try:
            self._activate()
        except GripperConnectionError:
            self.link.close()
            raise
        self.connected = True
        self.reason = "activated"
        self.width_m: float | None = None
        self.object_state = 0
        self.commands = 0
        self.rejected = 0
        self._state_pub = publisher(self, T.GRIPPER_STATE)
        self._diag_pub = diagnostics_publisher(self)
        subscription(self, T.SAFE_GRIPPER_CMD, self._on_command)
        steady_timer(self, 1.0 / self.cfg.poll_hz, self._poll)
        diagnostics_period_s = positive_parameter("diagnostics_period_s", p["diagnostics_period_s"])
        steady_timer(self, diagnostics_period_s, self._publish_diagnostics)
        self.get_logger().info(f"gripper up: Robotiq at {self.link.where}, commands from {T.SAFE_GRIPPER_CMD.name}")

    def _activate(self) -> None:
        if self.link.get("STA") != ACTIVATED:
            self.link.set(act=1)  # the 2F-85 opens and closes once to calibrate
            deadline = time.monotonic() + self.cfg.activate_timeout_s
            while self.link.get("STA") != ACTIVATED:
                if time.monotonic() > deadline:
                    raise GripperConnectionError(f"the gripper at {self.link.where} did not activate within "
                                                 f"{self.cfg.activate_timeout_s:g} s (GET STA never said 3)")
                time.sleep(0.05)
        self.link.set(gto=1, spe=speed_to_register(self.cfg.speed_m_s, self.cfg),
                      **{"for": force_to_register(self.cfg.default_force_n, self.cfg)})

    def _on_command(self, msg) -> None:  # noqa: ANN001
        if not self.connected:
            return
        try:
            data = geometry.msg_to_joint_state(msg, expected_names=[T.GRIPPER_JOINT])
        except MessageFormatError as error:
            self.rejected += 1
            self.get_logger().warning(f"rejected gripper command: {error}")
            return
        force_n = float(data.effort[0]) if data.effort.size else self.cfg.default_force_n
        values = {"pos": width_to_position(float(data.position[0]), self.cfg),
                  "spe": speed_to_register(self.cfg.speed_m_s, self.cfg),
                  "for": force_to_register(force_n, self.cfg), "gto": 1}
        try:
            self.link.set(**values)
        except GripperConnectionError as error:
            self._lost(str(error))
            return
        self.commands += 1

    def _poll(self) -> None:
        if not self.connected:
            return
        try:
            position = self.link.get("POS")
            self.object_state = self.link.get("OBJ")
        except GripperConnectionError as error:
            self._lost(str(error))
            return
        self.width_m = position_to_width(position, self.cfg)
        self._state_pub.publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [self.width_m], stamp_ns=now_ns(self)))

    def _lost(self, why: str) -> None:
        self.connected = False
        self.reason = f"connection lost: {why}; the gripper holds its last target"
        self.get_logger().error(self.reason)
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        values = {"width_m": "" if self.width_m is None else f"{self.width_m:.4f}", "commands": self.commands,
                  "rejected": self.rejected, "object": OBJECT_STATES.get(self.object_state, self.object_state)}
        level = "ok" if self.connected else "error"
        self._diag_pub.publish(diagnostics(self, now_ns(self), [("robotiq", level, self.reason, values)]))

    def close(self) -> None:
        self.link.close()


def main(argv: list[str] | None = None) -> int:
    from vtdp_ros.nodes.common import run_main

    return run_main(lambda: [GripperNode()], argv)


if __name__ == "__main__":
    raise SystemExit(main())
