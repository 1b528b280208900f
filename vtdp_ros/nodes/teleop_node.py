"""teleop_node: a person drives the cell (keyboard or SpaceMouse) to record demonstrations, on either graph.

Publishes TwistStamped on TWIST_CMD and gripper targets on GRIPPER_CMD, the command topics every source uses, so
everything passes safety_node before reaching sim_robot / ur_rtde_node; episode start / end / abort events on
/vtdp/episode_events open and close recorder_node's bags. Run it by hand in a terminal next to a graph:

    .venv/bin/python -m vtdp_ros.nodes.teleop_node --ros-args -p task:=pour    # or: ros2 run vtdp_ros teleop_node

Keyboard (stdin; on a terminal no Enter is needed, and it is put back as it was on exit; a pipe works too):

    w / s  +x / -x      a / d  +y / -y      r / f  up / down        (TCP, along base axes or tool0: ``frame``)
    u / o  roll -/+     i / k  pitch -/+    j / l  yaw -/+
    c / v  close / open the gripper by gripper_step_m               space  stop now
    n  start an episode    m  end it (success)    b  abort it       h  this help

A key press moves for ``key_hold_s`` (the terminal's auto-repeat keeps a held key moving); when motion ends one
zero twist is sent. SpaceMouse (``device: spacemouse``, pyspacemouse, optional: ``pip install pyspacemouse==2.1.0``
and libhidapi): the six axes (deadband, scaled to the speeds) and two buttons (close fully / open fully).
Settings: ``teleop`` in config/real_cell.yaml.
"""

from __future__ import annotations

import os
import select
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from rclpy.node import Node
from scipy.spatial.transform import Rotation

from msgs_py import geometry, semantic
from msgs_py import topics as T
from msgs_py.errors import MessageFormatError
from vtdp_ros.nodes.common import declare, publisher, steady_timer, subscription
from vtdp_ros.nodes.real_cell_config import DEFAULT_PATH, TeleopConfig, load_teleop

# key -> (index into the 6-D [v; w] command, sign)
MOTION_KEYS = {"w": (0, 1), "s": (0, -1), "a": (1, 1), "d": (1, -1), "r": (2, 1), "f": (2, -1),
               "u": (3, -1), "o": (3, 1), "i": (4, -1), "k": (4, 1), "j": (5, -1), "l": (5, 1)}
HELP = __doc__.split("Keyboard", 1)[1].split("A key press", 1)[0].strip()
SENSOR_QOS = T.QosSpec("best_effort", "volatile", 1)


class KeyboardReader:
    """Non-blocking characters from a file descriptor (stdin by default; a pipe in tests)."""

    def __init__(self, fd: int | None = None) -> None:
        self.fd = sys.stdin.fileno() if fd is None else fd
        self.eof = False
        self._saved = None
        if os.isatty(self.fd):
            import termios
            import tty

            self._saved = termios.tcgetattr(self.fd)
            tty.setcbreak(self.fd)  # keys arrive one by one, without Enter; restored in close()

    def poll(self) -> str:
        """Every character available now ('' when none)."""
        if self.eof:
            return ""
        out = b""
        while select.select([self.fd], [], [], 0.0)[0]:
            chunk = os.read(self.fd, 64)
            if not chunk:
                self.eof = True
                break
            out += chunk
        return out.decode(errors="ignore")

    def close(self) -> None:
        if self._saved is not None:
            import termios

            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None


class SpaceMouseReader:
    """pyspacemouse: axes in [-1, 1] and buttons (optional dependency)."""

    def __init__(self) -> None:
        try:
            import pyspacemouse
        except ImportError as error:
            raise OSError(f"device spacemouse needs pyspacemouse ({error}): pip install pyspacemouse==2.1.0 "
                          "(and libhidapi), or set teleop.device: keyboard") from None
        self.lib = pyspacemouse
        try:
            opened = pyspacemouse.open()
        except Exception as error:  # noqa: BLE001 - hid errors have no common type
            raise OSError(f"cannot open the SpaceMouse: {error}") from None
        if not opened:
            raise OSError("no SpaceMouse found (pyspacemouse.open() failed); plug it in or check the udev rules")

    def read(self) -> tuple[np.ndarray, list[int]]:
        state = self.lib.read()
        axes = np.array([state.x, state.y, state.z, state.roll, state.pitch, state.yaw], float)
        return axes, list(getattr(state, "buttons", []))

    def close(self) -> None:
        try:
            self.lib.close()
        except Exception:  # noqa: BLE001, S110 - closing on shutdown
            pass


@dataclass
class TeleopState:
    """The ROS-free core: key presses / axes -> the 6-D command, the gripper target, episode events."""

    cfg: TeleopConfig
    width_max_m: float
    command: np.ndarray = field(default_factory=lambda: np.zeros(6))  # [v (m/s); w (rad/s)] in cfg.frame
    until_s: float = 0.0
    gripper_target_m: float | None = None
    events: list[str] = field(default_factory=list)

    def key(self, ch: str, now_s: float, measured_width_m: float | None) -> bool:
        """Apply one key; False when the key means nothing."""
        if ch in MOTION_KEYS:
            axis, sign = MOTION_KEYS[ch]
            speed = self.cfg.linear_speed_m_s if axis < 3 else self.cfg.angular_speed_rad_s
            if now_s >= self.until_s:
                self.command = np.zeros(6)
            self.command[axis] = sign * speed  # keys of different axes combine while both are held
            self.until_s = now_s + self.cfg.key_hold_s
        elif ch == " ":
            self.command, self.until_s = np.zeros(6), 0.0
        elif ch in ("c", "v"):
            start = self.gripper_target_m
            if start is None:
                start = self.width_max_m if measured_width_m is None else measured_width_m
            step = -self.cfg.gripper_step_m if ch == "c" else self.cfg.gripper_step_m
            self.gripper_target_m = float(np.clip(start + step, 0.0, self.width_max_m))
        elif ch in ("n", "m", "b"):
            self.events.append({"n": "start", "m": "end", "b": "abort"}[ch])
        else:
            return False
        return True

    def axes(self, axes: np.ndarray, buttons: list[int], now_s: float) -> None:
        axes = np.where(np.abs(axes) < self.cfg.deadband, 0.0, axes)
        scale = np.array([self.cfg.linear_speed_m_s] * 3 + [self.cfg.angular_speed_rad_s] * 3)
        self.command = np.clip(axes, -1.0, 1.0) * scale
        self.until_s = now_s + 2.0 / self.cfg.rate_hz if self.command.any() else 0.0
        if len(buttons) > 0 and buttons[0]:
            self.gripper_target_m = 0.0
        if len(buttons) > 1 and buttons[1]:
            self.gripper_target_m = self.width_max_m

    def active(self, now_s: float) -> np.ndarray | None:
        """The command to send now, or None when there is no motion."""
        if now_s < self.until_s and self.command.any():
            return self.command.copy()
        return None


def base_to_tool0_twist(command6: np.ndarray, tcp_quat_xyzw: np.ndarray,
                        tcp_offset_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A TCP velocity along base axes -> the TwistStamped convention (tool0 origin's velocity, in tool0)."""
    rotation = Rotation.from_quat(tcp_quat_xyzw).as_matrix()
    v_tcp, angular = rotation.T @ command6[:3], rotation.T @ command6[3:]
    return v_tcp - np.cross(angular, [0.0, 0.0, tcp_offset_m]), angular


class TeleopNode(Node):
    def __init__(self, keyboard_fd: int | None = None) -> None:
        super().__init__("teleop")
        p = declare(self, {"config": DEFAULT_PATH, "task": "teleop", "episode_prefix": "teleop"})
        self.cfg = load_teleop(p["config"])
        from sim_bridge.config import load_cell_config

        gripper = load_cell_config().robot.gripper
        self.tcp_offset_m, width_max_m = float(gripper.tcp_offset_from_tool0_m), float(gripper.width_max_m)
        self.task, self.prefix = str(p["task"]), str(p["episode_prefix"])
        self.state = TeleopState(self.cfg, width_max_m)
        self.keyboard = KeyboardReader(keyboard_fd) if self.cfg.device == "keyboard" else None
        self.spacemouse = SpaceMouseReader() if self.cfg.device == "spacemouse" else None
        self.tcp_quat: np.ndarray | None = None
        self.width_m: float | None = None
        self.episode_id: str | None = None
        self._sent_gripper: float | None = None
        self._moving = False
        self._warned = False
        self._twist_pub = publisher(self, T.TWIST_CMD)
        self._gripper_pub = publisher(self, T.GRIPPER_CMD)
        self._events_pub = publisher(self, T.EPISODE_EVENTS)
        subscription(self, T.TCP_POSE, self._on_tcp, qos=SENSOR_QOS)
        subscription(self, T.GRIPPER_STATE, self._on_width, qos=SENSOR_QOS)
        steady_timer(self, 1.0 / self.cfg.rate_hz, self._tick)
        if self.keyboard is not None and os.isatty(self.keyboard.fd):
            print(HELP, file=sys.stderr, flush=True)
        self.get_logger().info(f"teleop up: {self.cfg.device}, frame {self.cfg.frame}, -> {T.TWIST_CMD.name}")

    def _on_tcp(self, msg) -> None:  # noqa: ANN001
        try:
            self.tcp_quat = geometry.msg_to_pose(msg)[1]
        except MessageFormatError as error:
            self.get_logger().warning(f"bad TCP pose: {error}")

    def _on_width(self, msg) -> None:  # noqa: ANN001
        try:
            self.width_m = float(geometry.msg_to_joint_state(msg, expected_names=[T.GRIPPER_JOINT]).position[0])
        except MessageFormatError as error:
            self.get_logger().warning(f"bad gripper state: {error}")

    def _tick(self) -> None:
        now_s = time.monotonic()
        if self.keyboard is not None:
            for ch in self.keyboard.poll():
                if ch == "h":
                    print(HELP, file=sys.stderr, flush=True)
                elif not self.state.key(ch.lower(), now_s, self.width_m) and not ch.isspace():
                    self.get_logger().info(f"key {ch!r} does nothing (h: help)")
        if self.spacemouse is not None:
            self.state.axes(*self.spacemouse.read(), now_s)
        for event in self.state.events:
            self._episode(event)
        self.state.events.clear()
        target = self.state.gripper_target_m
        if target is not None and target != self._sent_gripper:
            self._gripper_pub.publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [target],
                                                                  effort=[self.cfg.gripper_force_n]))
            self._sent_gripper = target
        command = self.state.active(now_s)
        if command is not None and self.cfg.frame == "base":
            if self.tcp_quat is None:
                if not self._warned:
                    self.get_logger().warning(f"no TCP pose on {T.TCP_POSE.name} yet: base-frame motion waits for it")
                    self._warned = True
                command = None
            else:
                linear, angular = base_to_tool0_twist(command, self.tcp_quat, self.tcp_offset_m)
        elif command is not None:
            linear, angular = command[:3] - np.cross(command[3:], [0.0, 0.0, self.tcp_offset_m]), command[3:]
        if command is not None:
            self._twist_pub.publish(geometry.twist_to_msg(linear, angular, T.TOOL0_FRAME,
                                                          self.get_clock().now().nanoseconds))
            self._moving = True
        elif self._moving:
            self._twist_pub.publish(geometry.twist_to_msg(np.zeros(3), np.zeros(3), T.TOOL0_FRAME,
                                                          self.get_clock().now().nanoseconds))
            self._moving = False

    def _episode(self, event: str) -> None:
        if event == "start":
            if self.episode_id is not None:
                self._publish_event("abort", success=False)  # a new start aborts the open one (recorder does too)
            self.episode_id = f"{self.prefix}_{self.task}_{time.strftime('%Y%m%d_%H%M%S')}_{time.time_ns() % 1000:03d}"
            self._publish_event("start")
        elif self.episode_id is None:
            self.get_logger().warning(f"no episode to {event} (n starts one)")
            return
        else:
            self._publish_event(event, success=event == "end")
            self.episode_id = None

    def _publish_event(self, event: str, success: bool = False) -> None:
        message = semantic.EpisodeEvent(event, episode_id=self.episode_id or "", task=self.task, success=success,
                                        info={"source": "teleop", "device": self.cfg.device})
        self._events_pub.publish(semantic.encode(message))
        self.get_logger().info(f"episode {event}: {self.episode_id}")

    def close(self) -> None:
        if self.keyboard is not None:
            self.keyboard.close()
        if self.spacemouse is not None:
            self.spacemouse.close()


def main(argv: list[str] | None = None) -> int:
    from vtdp_ros.nodes.common import run_main

    return run_main(lambda: [TeleopNode()], argv)


if __name__ == "__main__":
    raise SystemExit(main())
