"""ur_rtde_node: a UR5 through RTDE (PyPI ur-rtde), with sim_robot_node's state topics and twist command.

Publishes /joint_states, the TCP pose in base and the F/T wrench at tool0 (the sim's topics, types and frames);
executes TwistStamped commands (tool0 velocity in tool0, as sim_robot takes them) by streaming speedL at
``control_hz`` (125 Hz) from the newest command. It listens on safety_node's output (SAFE_TWIST_CMD), never on
the raw command topic, so every command has passed the safety gate; the gripper is gripper_node's (Robotiq
socket), not this node's. Settings: the ``ur_rtde`` section of config/real_cell.yaml (robot IP, TCP offset).

Defence in depth on top of safety_node: speeds are bounded again (config/safety.yaml), a command older than
``stale_command_ms`` stops the arm (speedStop), and the control script's watchdog (setWatchdog) stops the arm by
itself if this node stops kicking it (process killed, network down).

Failure behaviour:
- robot unreachable at start: one error line (``ur_rtde_node: error: cannot connect to the UR at ...``), exit 2;
- connection lost mid-run: the stream stops (speedStop is tried), /diagnostics ERROR and /ur_rtde/status say
  why; the node stays up reporting it (restart it once the cable / controller is back);
- protective stop / emergency stop / safeguard stop (RTDE safety mode): no speedL is sent while it lasts,
  /diagnostics ERROR names the mode; motion resumes only with a command that arrives after the mode is
  NORMAL again (the control script is re-uploaded if the stop ended it).

The RTDE-facing part is :class:`RtdeLink` (``rtde_control.RTDEControlInterface`` + ``rtde_receive.
RTDEReceiveInterface``). There is no robot on the development machines: the tests pass a fake that speaks the
same API (tests/real/fake_rtde.py); the real classes are the default.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from rclpy.node import Node
from scipy.spatial.transform import Rotation
from std_msgs.msg import String

from msgs_py import geometry
from msgs_py import topics as T
from msgs_py.errors import MessageFormatError
from vtdp_ros.graph.config import load_safety
from vtdp_ros.graph.safety import CommandWatchdog, action_to_twist, filter_action, twist_to_action
from vtdp_ros.nodes.common import (
    declare,
    diagnostics,
    diagnostics_publisher,
    now_ns,
    publisher,
    steady_timer,
    subscription,
)
from vtdp_ros.nodes.real_cell_config import DEFAULT_PATH, UrRtdeConfig, load_ur_rtde

# RTDE safety_mode (UR's SafetyMode, as ur_dashboard_msgs/SafetyMode numbers it)
SAFETY_MODES = {1: "NORMAL", 2: "REDUCED", 3: "PROTECTIVE_STOP", 4: "RECOVERY", 5: "SAFEGUARD_STOP",
                6: "SYSTEM_EMERGENCY_STOP", 7: "ROBOT_EMERGENCY_STOP", 8: "VIOLATION", 9: "FAULT",
                10: "VALIDATE_JOINT_ID", 11: "UNDEFINED_SAFETY_MODE", 12: "AUTOMATIC_MODE_SAFEGUARD_STOP",
                13: "SYSTEM_THREE_POSITION_ENABLING_STOP"}
MOVING_MODES = (1, 2)  # NORMAL, REDUCED: the arm may move
SPEED_STOP_DECELERATION_M_S2 = 2.0  # speedStop's deceleration (ur-rtde's default 10 is abrupt for a gripper)


class RobotConnectionError(OSError):
    """The UR controller cannot be reached over RTDE (run_main prints it as one line, exit 2)."""


class RtdeControl(Protocol):
    """The part of rtde_control.RTDEControlInterface this node uses."""

    def speedL(self, xd: list[float], acceleration: float, time: float) -> bool: ...  # noqa: A002, N802
    def speedStop(self, a: float) -> None: ...  # noqa: N802
    def setTcp(self, tcp_offset: list[float]) -> bool: ...  # noqa: N802
    def setWatchdog(self, min_frequency: float) -> bool: ...  # noqa: N802
    def kickWatchdog(self) -> bool: ...  # noqa: N802
    def isConnected(self) -> bool: ...  # noqa: N802
    def isProgramRunning(self) -> bool: ...  # noqa: N802
    def reuploadScript(self) -> bool: ...  # noqa: N802
    def stopScript(self) -> None: ...  # noqa: N802
    def disconnect(self) -> None: ...


class RtdeReceive(Protocol):
    """The part of rtde_receive.RTDEReceiveInterface this node uses."""

    def getActualQ(self) -> list[float]: ...  # noqa: N802
    def getActualQd(self) -> list[float]: ...  # noqa: N802
    def getActualTCPPose(self) -> list[float]: ...  # noqa: N802
    def getActualTCPForce(self) -> list[float]: ...  # noqa: N802
    def getSafetyMode(self) -> int: ...  # noqa: N802
    def isConnected(self) -> bool: ...  # noqa: N802
    def disconnect(self) -> None: ...


@dataclass
class RtdeLink:
    control: RtdeControl
    receive: RtdeReceive


Connect = Callable[[str], RtdeLink]


@contextmanager
def _native_output_captured() -> Iterator[list[str]]:
    """ur-rtde prints its own 'connect: Connection refused' lines (C++ std::cout/cerr): keep them for our one
    error line instead of letting them reach the terminal."""
    captured: list[str] = []
    with tempfile.TemporaryFile(mode="w+b") as sink:
        saved = [os.dup(1), os.dup(2)]
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            yield captured
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            captured += [line.strip() for line in sink.read().decode(errors="replace").splitlines() if line.strip()]


def connect_rtde(robot_ip: str) -> RtdeLink:
    """The real RTDE interfaces (receive first: it needs no control script), or RobotConnectionError."""
    try:
        import rtde_control
        import rtde_receive
    except ImportError as error:
        raise RobotConnectionError(f"ur-rtde is not installed ({error}); pip install -r requirements.txt") from None
    receive = None
    with _native_output_captured() as native:
        try:
            receive = rtde_receive.RTDEReceiveInterface(robot_ip)
            control = rtde_control.RTDEControlInterface(robot_ip)
        except RuntimeError as error:
            failure = str(error)
            if receive is not None:
                receive.disconnect()  # the control interface failed after the receive one connected
        else:
            failure = ""
    if not failure:
        for line in native:  # ur-rtde's own messages on a successful connect are not lost
            print(f"ur-rtde: {line}", file=sys.stderr, flush=True)
    else:
        detail = "; ".join(dict.fromkeys([*native, failure]))
        raise RobotConnectionError(f"cannot connect to the UR at {robot_ip} over RTDE (ports 30004/30002): {detail}; "
                                   "check the cable, the IP (config/real_cell.yaml ur_rtde.robot_ip) and that the "
                                   "robot is powered on in remote control mode")
    return RtdeLink(control, receive)


def tool0_twist_to_speedl(linear_mps: np.ndarray, angular_radps: np.ndarray, tcp_rotvec: np.ndarray,
                          tcp_offset_m: float) -> list[float]:
    """TwistStamped (tool0 origin's velocity, in tool0) -> speedL's TCP velocity in base [v; w]."""
    rotation = Rotation.from_rotvec(tcp_rotvec).as_matrix()  # tool0 and the TCP share orientation
    v_tcp = np.asarray(linear_mps, float) + np.cross(angular_radps, [0.0, 0.0, tcp_offset_m])
    return [*(rotation @ v_tcp), *(rotation @ np.asarray(angular_radps, float))]


def tcp_force_to_tool0_wrench(tcp_force: np.ndarray, tcp_rotvec: np.ndarray,
                              tcp_offset_m: float) -> tuple[np.ndarray, np.ndarray]:
    """getActualTCPForce (force, torque at the TCP in base) -> (force, torque) at tool0 in tool0."""
    rotation = Rotation.from_rotvec(tcp_rotvec).as_matrix()
    force = rotation.T @ np.asarray(tcp_force[:3], float)
    torque_tcp = rotation.T @ np.asarray(tcp_force[3:6], float)
    return force, torque_tcp + np.cross([0.0, 0.0, tcp_offset_m], force)  # moment about tool0's origin


class UrRtdeNode(Node):
    def __init__(self, connect: Connect | None = None, context=None, config: str = DEFAULT_PATH) -> None:  # noqa: ANN001
        """``connect``: robot IP -> RtdeLink (default: the real ur-rtde classes); ``context``: an rclpy context
        (default: the global one); ``config``: the default of the ``config`` parameter."""
        super().__init__("ur_rtde", context=context)
        p = declare(self, {"config": config, "safety_config": "config/safety.yaml"})
        self.cfg: UrRtdeConfig = load_ur_rtde(p["config"])
        self.limits = load_safety(p["safety_config"])
        self.link = (connect or connect_rtde)(self.cfg.robot_ip)
        self.link.control.setTcp(list(self.cfg.tcp_offset))
        if self.cfg.watchdog_min_hz is not None:
            self.link.control.setWatchdog(self.cfg.watchdog_min_hz)
        self._pubs = {s.name: publisher(self, s) for s in (T.JOINT_STATES, T.TCP_POSE, T.FT_WRENCH)}
        self._status_pub = publisher(self, T.ROBOT_STATUS)
        self._diag_pub = diagnostics_publisher(self)
        self._lock = threading.Lock()
        self._watchdog = CommandWatchdog(self.limits.stale_command_ms)
        self._fed_s: float | None = None  # when the newest command arrived
        self.connected = True
        self.streaming = False
        self.safety_mode = 1
        self.reason = "connected"
        self._blocked_since_s: float | None = None  # a stop: commands older than its end are not resumed
        self.cycles = 0
        self.speedl_calls = 0
        self.rejected = 0
        self._published_status: dict[str, Any] | None = None
        subscription(self, T.SAFE_TWIST_CMD, self._on_twist)
        steady_timer(self, self.cfg.diagnostics_period_s, self._publish_diagnostics)
        self._stop = threading.Event()
        self._publish_every = max(1, round(self.cfg.control_hz / self.cfg.state_publish_hz))
        self._thread = threading.Thread(target=self._control_loop, name="ur_rtde-control", daemon=True)
        self._thread.start()
        self.get_logger().info(f"ur_rtde up: {self.cfg.robot_ip}, speedL at {self.cfg.control_hz:g} Hz from "
                               f"{T.SAFE_TWIST_CMD.name}")

    # ---- commands -----------------------------------------------------------------------------------
    def _on_twist(self, msg) -> None:  # noqa: ANN001
        try:
            if msg.header.frame_id not in (T.TOOL0_FRAME, ""):
                raise MessageFormatError("header.frame_id", f"expected '{T.TOOL0_FRAME}', got '{msg.header.frame_id}'")
            linear, angular = geometry.msg_to_twist(msg)
        except MessageFormatError as error:
            self.rejected += 1
            self.get_logger().warning(f"rejected twist: {error}")
            linear, angular = np.zeros(3), np.zeros(3)  # a bad command is a stop
        dt_s = 1.0 / self.cfg.control_hz
        action = np.concatenate([twist_to_action(linear, angular, dt_s, self.cfg.tcp_offset_z_m), [0.0]])
        bounded = filter_action(action, self.limits, dt_s).action  # defence in depth: speeds only
        linear, angular = action_to_twist(bounded[:6], dt_s, self.cfg.tcp_offset_z_m)
        with self._lock:
            self._fed_s = time.monotonic()
            self._watchdog.feed(np.concatenate([linear, angular]), self._fed_s)

    # ---- the 125 Hz loop ----------------------------------------------------------------------------
    def _control_loop(self) -> None:
        period_s = 1.0 / self.cfg.control_hz
        next_s = time.monotonic()
        while not self._stop.is_set():
            try:
                self._cycle(period_s)
            except Exception as error:  # RuntimeError from ur-rtde: the socket is gone
                self._connection_lost(f"RTDE call failed: {error}")
                return
            next_s += period_s
            delay_s = next_s - time.monotonic()
            if delay_s > 0:
                self._stop.wait(delay_s)
            else:
                next_s = time.monotonic()  # overran: do not try to catch up with a burst

    def _cycle(self, period_s: float) -> None:
        control, receive = self.link.control, self.link.receive
        if not (receive.isConnected() and control.isConnected()):
            self._connection_lost("the RTDE connection closed (isConnected() is false)")
            self._stop.set()
            return
        q, qd = receive.getActualQ(), receive.getActualQd()
        pose, force = np.asarray(receive.getActualTCPPose(), float), np.asarray(receive.getActualTCPForce(), float)
        mode = int(receive.getSafetyMode())
        now_s = time.monotonic()
        if mode != self.safety_mode:
            self._safety_mode_changed(mode, now_s)
        with self._lock:
            step, stale = self._watchdog.current(now_s)
            fed_s = self._fed_s
        blocked = self._blocked_since_s is not None and (fed_s is None or fed_s <= self._blocked_since_s)
        if mode not in MOVING_MODES or blocked or stale or not step.any():
            if self.streaming:
                self.streaming = False
                if mode in MOVING_MODES:
                    control.speedStop(SPEED_STOP_DECELERATION_M_S2)
        else:
            if self._blocked_since_s is not None:
                self._blocked_since_s = None
            if not control.isProgramRunning():  # a protective stop ended the control script
                control.reuploadScript()
            xd = tool0_twist_to_speedl(step[:3], step[3:], pose[3:6], self.cfg.tcp_offset_z_m)
            control.speedL(xd, self.cfg.speedl_acceleration_m_s2, period_s)
            self.speedl_calls += 1
            self.streaming = True
        if self.cfg.watchdog_min_hz is not None:
            control.kickWatchdog()
        if self.cycles % self._publish_every == 0:
            self._publish_state(q, qd, pose, force)
        self.cycles += 1
        self._publish_status()

    def _safety_mode_changed(self, mode: int, now_s: float) -> None:
        name = SAFETY_MODES.get(mode, f"UNKNOWN({mode})")
        old = SAFETY_MODES.get(self.safety_mode, str(self.safety_mode))
        self.safety_mode = mode
        if mode in MOVING_MODES:
            if self._blocked_since_s is not None:
                self._blocked_since_s = now_s  # commands sent during the stop do not resume: only newer ones
            self.reason = f"safety mode {name} (was {old}): send a new command to move"
            self.get_logger().warning(self.reason)
        else:
            self._blocked_since_s = now_s
            self.reason = f"{name}: motion stopped by the robot; clear it on the teach pendant"
            self.get_logger().error(self.reason)
        self._publish_diagnostics()

    def _connection_lost(self, why: str) -> None:
        if not self.connected:
            return
        self.connected, self.streaming = False, False
        try:
            self.link.control.speedStop(SPEED_STOP_DECELERATION_M_S2)
            stopped = "speedStop sent"
        except Exception as error:  # noqa: BLE001 - the link is gone; the control script's watchdog stops the arm
            stopped = f"speedStop failed ({error}); the control script's watchdog stops the arm"
        self.reason = f"connection to the UR at {self.cfg.robot_ip} lost: {why}; stream stopped, {stopped}"
        self.get_logger().error(self.reason)
        self._publish_status()
        self._publish_diagnostics()

    # ---- publishing ---------------------------------------------------------------------------------
    def _publish_state(self, q: list[float], qd: list[float], pose: np.ndarray, tcp_force: np.ndarray) -> None:
        stamp = now_ns(self)
        quat = Rotation.from_rotvec(pose[3:6]).as_quat()
        force, torque = tcp_force_to_tool0_wrench(tcp_force, pose[3:6], self.cfg.tcp_offset_z_m)
        self._pubs[T.JOINT_STATES.name].publish(geometry.joint_state_to_msg(T.UR_JOINT_NAMES, q, qd, stamp_ns=stamp))
        self._pubs[T.TCP_POSE.name].publish(geometry.pose_to_msg(pose[:3], quat, T.BASE_FRAME, stamp))
        self._pubs[T.FT_WRENCH.name].publish(geometry.wrench_to_msg(force, torque, T.TOOL0_FRAME, stamp))

    def status(self) -> dict[str, Any]:
        return {"robot_ip": self.cfg.robot_ip, "connected": self.connected, "safety_mode": self.safety_mode,
                "safety_mode_name": SAFETY_MODES.get(self.safety_mode, f"UNKNOWN({self.safety_mode})"),
                "streaming": self.streaming, "reason": self.reason}

    def _publish_status(self) -> None:
        status = self.status()
        if status != self._published_status:
            self._published_status = status
            self._status_pub.publish(String(data=json.dumps(status)))

    def _publish_diagnostics(self) -> None:
        if not self.connected:
            level = "error"
        elif self.safety_mode not in MOVING_MODES:
            level = "error"
        else:
            level = "ok"
        values = {"speedl_calls": self.speedl_calls, "cycles": self.cycles, "rejected": self.rejected,
                  "safety_mode": SAFETY_MODES.get(self.safety_mode, self.safety_mode), "streaming": self.streaming}
        self._diag_pub.publish(diagnostics(self, now_ns(self), [("robot", level, self.reason, values)]))

    def close(self) -> None:
        """Stop the loop, stop the arm, release the control script (spin_nodes calls this on shutdown)."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self.connected:
            try:
                self.link.control.speedStop(SPEED_STOP_DECELERATION_M_S2)
                self.link.control.stopScript()
                self.link.control.disconnect()
                self.link.receive.disconnect()
            except Exception as error:  # noqa: BLE001 - shutting down anyway
                self.get_logger().warning(f"closing the RTDE link: {error}")


def main(argv: list[str] | None = None) -> int:
    from vtdp_ros.nodes.common import run_main

    return run_main(lambda: [UrRtdeNode()], argv)


if __name__ == "__main__":
    raise SystemExit(main())
