"""safety_node: the one gate between every command source and the robot driver, on both graphs.

Command sources (the skill executor, policy_node, teleop_node, anything else) publish TwistStamped on
TWIST_CMD (/servo_node/delta_twist_cmds) and gripper targets on GRIPPER_CMD (/gripper/command); this node
forwards what may be executed on SAFE_TWIST_CMD / SAFE_GRIPPER_CMD (/vtdp/safety/...), the only command topics
the hardware drivers (ur_rtde_node, gripper_node) listen on; on the sim graph sim_robot is remapped onto them
(config/graphs/sim.yaml). The filter is the command path's core (vtdp_ros.graph.safety, config/safety.yaml):

- velocity bounds (linear, angular) of :func:`filter_action`; the workspace box of :func:`bound_to_workspace`;
- contact-force limit from the pad wrench topics: above ``max_pad_normal_force_n`` a pad's motion into its
  contact and further gripper closing are removed; a closing gripper is held at its measured width;
- stale-sensor stop: TCP pose, gripper width, pad wrenches and pad poses older than ``stale_sensor_ms`` (or
  never seen) -> every twist becomes zero and no gripper target is forwarded (it keeps the last one);
- stale-command stop: no twist for ``stale_command_ms`` after a moving one -> one zero twist is sent;
- a malformed command (NaN, wrong frame, wrong joint name) is replaced by a zero twist / dropped.

sim_robot_node keeps its internal filter (the same core) as defence in depth, and ur_rtde_node bounds speeds
and stops on stale commands itself too.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from rclpy.node import Node

from msgs_py import geometry
from msgs_py import topics as T
from msgs_py.errors import MessageFormatError
from vtdp_ros.graph.config import SafetyLimits, WorkspaceBox, load_safety, load_workspace
from vtdp_ros.graph.safety import (
    PadContact,
    action_to_twist,
    bound_to_workspace,
    filter_action,
    pad_normal_in_tcp,
    twist_to_action,
)
from vtdp_ros.nodes.common import declare, diagnostics, diagnostics_publisher, publisher, steady_timer, subscription
from vtdp_ros.nodes.real_cell_config import positive_parameter

# sensors may come from best-effort drivers (realsense-ros / GelSight nodes with SENSOR_DATA QoS): a
# best-effort reader matches both reliable and best-effort writers
SENSOR_QOS = T.QosSpec("best_effort", "volatile", 1)
_DT_S = 0.05  # filter_action bounds per-step deltas; any dt gives the same bound on a velocity


def _sensor_names() -> list[str]:
    names = [T.TCP_POSE.name, T.GRIPPER_STATE.name]
    for side in T.PAD_SIDES:
        pads = T.pad_topics(side)
        names += [pads.contact.name, pads.pose.name]
    return names


@dataclass
class Verdict:
    """What to send for one command, and why it differs from the request."""

    linear_mps: np.ndarray
    angular_radps: np.ndarray
    flags: list[str] = field(default_factory=list)


class CommandGate:
    """The node's logic without ROS: sensor state in, filtered commands out (times: monotonic seconds)."""

    def __init__(self, limits: SafetyLimits, workspace: WorkspaceBox, tcp_offset_m: float, width_max_m: float,
                 sensors: list[str] | None = None) -> None:
        self.limits, self.workspace = limits, workspace
        self.tcp_offset_m, self.width_max_m = tcp_offset_m, width_max_m
        self.sensors = list(_sensor_names() if sensors is None else sensors)
        self.last_seen_s: dict[str, float] = {}
        self.tcp: tuple[np.ndarray, np.ndarray] | None = None
        self.width_m: float | None = None
        self.pad_force_n: dict[str, float] = {}
        self.pad_quat: dict[str, np.ndarray] = {}
        self.last_target_m: float | None = None  # the last gripper width sent on

    # ---- sensors ------------------------------------------------------------------------------------
    def seen(self, name: str, now_s: float) -> None:
        self.last_seen_s[name] = now_s

    def stale_sensors(self, now_s: float) -> list[str]:
        limit_s = self.limits.stale_sensor_ms / 1000.0
        return [n for n in self.sensors if n not in self.last_seen_s or now_s - self.last_seen_s[n] > limit_s]

    def contacts(self) -> list[PadContact]:
        if self.tcp is None:
            return []
        return [PadContact(side, force, pad_normal_in_tcp(self.tcp[1], self.pad_quat[side]))
                for side, force in self.pad_force_n.items() if side in self.pad_quat]

    def over_limit(self) -> list[str]:
        return [s for s, f in self.pad_force_n.items() if f > self.limits.max_pad_normal_force_n]

    # ---- commands -----------------------------------------------------------------------------------
    def twist(self, linear_mps: np.ndarray, angular_radps: np.ndarray, now_s: float) -> Verdict:
        stale = self.stale_sensors(now_s)
        if stale:
            return Verdict(np.zeros(3), np.zeros(3), [f"stale_sensor:{n}" for n in stale])
        assert self.tcp is not None  # not stale, so seen
        action = np.concatenate([twist_to_action(linear_mps, angular_radps, _DT_S, self.tcp_offset_m), [0.0]])
        filtered = filter_action(action, self.limits, _DT_S, self.contacts())
        linear, angular = action_to_twist(filtered.action[:6], _DT_S, self.tcp_offset_m)
        linear, box_flags = bound_to_workspace(
            linear, angular, self.tcp[0], self.tcp[1], np.asarray(self.workspace.tcp_min_m),
            np.asarray(self.workspace.tcp_max_m), self.tcp_offset_m, self.limits.stale_command_ms / 1000.0)
        return Verdict(linear, angular, filtered.flags + box_flags)

    def gripper(self, target_m: float, force_n: float | None, now_s: float) -> tuple[float | None, float | None,
                                                                                    list[str]]:
        """(width to send or None = send nothing, force, flags) for a width target.

        Nothing is sent while sensors are stale (the gripper keeps its last target). Over the contact limit the
        target may not close past the last one sent (the measured width when none was): no further closing, as
        in the core's filter_action; opening stays allowed."""
        flags: list[str] = []
        if self.stale_sensors(now_s):
            return None, force_n, ["stale_sensor"]
        clipped = float(np.clip(target_m, 0.0, self.width_max_m))
        if clipped != target_m:
            flags.append("gripper_range")
        if force_n is not None and force_n > self.limits.max_pad_normal_force_n:
            force_n = self.limits.max_pad_normal_force_n
            flags.append("gripper_force")
        over = self.over_limit()
        floor = self.last_target_m if self.last_target_m is not None else self.width_m
        if over and floor is not None and clipped < floor:
            clipped = floor
            flags += [f"contact_limit_{side}" for side in over]
        return clipped, force_n, flags


def _robot_defaults() -> tuple[float, float]:
    from sim_bridge.config import load_cell_config

    gripper = load_cell_config().robot.gripper
    return float(gripper.tcp_offset_from_tool0_m), float(gripper.width_max_m)


class SafetyNode(Node):
    def __init__(self) -> None:
        super().__init__("safety")
        tcp_offset_m, width_max_m = _robot_defaults()
        p = declare(self, {"safety_config": "config/safety.yaml", "diagnostics_period_s": 0.5})
        period_s = positive_parameter("diagnostics_period_s", p["diagnostics_period_s"])
        self.gate = CommandGate(load_safety(p["safety_config"]), load_workspace(p["safety_config"]),
                                tcp_offset_m, width_max_m)
        self.counts = {"twists_in": 0, "twists_out": 0, "twists_modified": 0, "twists_zeroed": 0,
                       "rejected": 0, "gripper_in": 0, "gripper_out": 0, "gripper_limited": 0, "stale_stops": 0}
        self.flags: set[str] = set()
        self._last_in_s: float | None = None
        self._moving = False
        self._twist_pub = publisher(self, T.SAFE_TWIST_CMD)
        self._gripper_pub = publisher(self, T.SAFE_GRIPPER_CMD)
        self._diag_pub = diagnostics_publisher(self)
        subscription(self, T.TWIST_CMD, self._on_twist)
        subscription(self, T.GRIPPER_CMD, self._on_gripper)
        subscription(self, T.TCP_POSE, self._on_tcp, qos=SENSOR_QOS)
        subscription(self, T.GRIPPER_STATE, self._on_width, qos=SENSOR_QOS)
        for side in T.PAD_SIDES:
            pads = T.pad_topics(side)
            subscription(self, pads.contact, lambda m, s=side: self._on_contact(s, m), qos=SENSOR_QOS)
            subscription(self, pads.pose, lambda m, s=side: self._on_pad_pose(s, m), qos=SENSOR_QOS)
        steady_timer(self, 0.02, self._check_stale_command)
        steady_timer(self, period_s, self._publish_diagnostics)
        self.get_logger().info(f"safety up: {T.TWIST_CMD.name} -> {T.SAFE_TWIST_CMD.name}, "
                               f"{T.GRIPPER_CMD.name} -> {T.SAFE_GRIPPER_CMD.name}")

    # ---- sensors --------------------------------------------------------------------------------
    def _sensor(self, name: str, parse, store) -> None:  # noqa: ANN001
        try:
            store(parse())
        except MessageFormatError as error:
            self.get_logger().warning(f"bad {name}: {error}")
            return
        self.gate.seen(name, time.monotonic())

    def _on_tcp(self, msg) -> None:  # noqa: ANN001
        self._sensor(T.TCP_POSE.name, lambda: geometry.msg_to_pose(msg), lambda v: setattr(self.gate, "tcp", v))

    def _on_width(self, msg) -> None:  # noqa: ANN001
        def store(data) -> None:  # noqa: ANN001
            self.gate.width_m = float(data.position[0])

        self._sensor(T.GRIPPER_STATE.name,
                     lambda: geometry.msg_to_joint_state(msg, expected_names=[T.GRIPPER_JOINT]), store)

    def _on_contact(self, side: str, msg) -> None:  # noqa: ANN001
        def store(contact) -> None:  # noqa: ANN001
            self.gate.pad_force_n[side] = contact[0]

        self._sensor(T.pad_topics(side).contact.name, lambda: geometry.wrench_msg_to_contact(msg), store)

    def _on_pad_pose(self, side: str, msg) -> None:  # noqa: ANN001
        def store(pose) -> None:  # noqa: ANN001
            self.gate.pad_quat[side] = pose[1]

        self._sensor(T.pad_topics(side).pose.name, lambda: geometry.msg_to_pose(msg), store)

    # ---- commands -------------------------------------------------------------------------------
    def _on_twist(self, msg) -> None:  # noqa: ANN001
        now_s = time.monotonic()
        self.counts["twists_in"] += 1
        self._last_in_s = now_s
        try:
            if msg.header.frame_id not in (T.TOOL0_FRAME, ""):
                raise MessageFormatError("header.frame_id",
                                         f"expected '{T.TOOL0_FRAME}', got '{msg.header.frame_id}'")
            linear, angular = geometry.msg_to_twist(msg)
        except MessageFormatError as error:
            self.counts["rejected"] += 1
            self.get_logger().warning(f"rejected twist (sending a stop): {error}")
            self._send_twist(np.zeros(3), np.zeros(3), msg.header.stamp)
            self._set_flags({"invalid_command"})
            return
        verdict = self.gate.twist(linear, angular, now_s)
        changed = not (np.allclose(verdict.linear_mps, linear) and np.allclose(verdict.angular_radps, angular))
        if changed:
            self.counts["twists_modified"] += 1
        if changed and not (verdict.linear_mps.any() or verdict.angular_radps.any()):
            self.counts["twists_zeroed"] += 1
        self._send_twist(verdict.linear_mps, verdict.angular_radps, msg.header.stamp)
        self._set_flags(set(verdict.flags))

    def _send_twist(self, linear: np.ndarray, angular: np.ndarray, stamp) -> None:  # noqa: ANN001
        out = geometry.twist_to_msg(linear, angular, T.TOOL0_FRAME)
        out.header.stamp = stamp
        self._twist_pub.publish(out)
        self.counts["twists_out"] += 1
        self._moving = bool(np.any(linear) or np.any(angular))

    def _check_stale_command(self) -> None:
        if (self._moving and self._last_in_s is not None
                and time.monotonic() - self._last_in_s > self.gate.limits.stale_command_ms / 1000.0):
            stop = geometry.twist_to_msg(np.zeros(3), np.zeros(3), T.TOOL0_FRAME)
            stop.header.stamp = self.get_clock().now().to_msg()
            self._twist_pub.publish(stop)
            self.counts["twists_out"] += 1
            self.counts["stale_stops"] += 1
            self._moving = False
            self._set_flags({"stale_command"})

    def _on_gripper(self, msg) -> None:  # noqa: ANN001
        self.counts["gripper_in"] += 1
        try:
            data = geometry.msg_to_joint_state(msg, expected_names=[T.GRIPPER_JOINT])
        except MessageFormatError as error:
            self.counts["rejected"] += 1
            self.get_logger().warning(f"rejected gripper command: {error}")
            self._set_flags({"invalid_command"})
            return
        force = float(data.effort[0]) if data.effort.size else None
        width, force, flags = self.gate.gripper(float(data.position[0]), force, time.monotonic())
        self._set_flags(set(flags))
        if flags:
            self.counts["gripper_limited"] += 1
        if width is None:
            return
        self._send_gripper(width, force, data.stamp_ns)

    def _send_gripper(self, width_m: float, force_n: float | None, stamp_ns: int) -> None:
        effort = None if force_n is None else [force_n]
        self._gripper_pub.publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [width_m], effort=effort,
                                                              stamp_ns=stamp_ns))
        self.counts["gripper_out"] += 1
        self.gate.last_target_m = width_m

    # ---- status ---------------------------------------------------------------------------------
    def _set_flags(self, flags: set[str]) -> None:
        if flags != self.flags:
            self.flags = flags
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        flags = self.flags
        level = ("error" if any(f.startswith(("stale_sensor", "invalid")) for f in flags)
                 else "warn" if flags else "ok")
        status = ("command_gate", level, ",".join(sorted(flags)) or "nominal", dict(self.counts))
        self._diag_pub.publish(diagnostics(self, self.get_clock().now().nanoseconds, [status]))



def main(argv: list[str] | None = None) -> int:
    from vtdp_ros.nodes.common import run_main

    return run_main(lambda: [SafetyNode()], argv)


if __name__ == "__main__":
    raise SystemExit(main())
