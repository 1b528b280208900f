"""CellClient: drive the cell through its topics from any rclpy node (skill executor, policy, eval).

Not a node itself: give it the node (and executor) you already spin. ``step(action7)`` turns the
paper's 7-D relative TCP command into the gripper target and the TwistStamped of one control
step; in lockstep mode it waits for the state that step produces. ``reset(task, seed)`` goes
through the sim_robot parameters and ``/sim/reset``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter

from msgs_py import geometry, semantic
from msgs_py import topics as T
from vtdp_ros.graph.safety import action_to_twist
from vtdp_ros.nodes.common import publisher, subscription


@dataclass
class CellState:
    """Newest state seen on the UR driver and gripper topics."""

    tcp_position_m: np.ndarray | None = None
    tcp_quat_xyzw: np.ndarray | None = None
    tcp_stamp_ns: int = -1
    gripper_width_m: float | None = None
    states_received: int = 0
    pad_normal_force_n: dict[str, float] = field(default_factory=dict)


class CellClient:
    """Commands and state of the (simulated or real) cell over the topic contract."""

    def __init__(self, node: Node, executor: Any, control_dt_s: float, tcp_offset_m: float) -> None:
        self.node, self.executor = node, executor
        self.control_dt_s, self.tcp_offset_m = control_dt_s, tcp_offset_m
        self.state = CellState()
        self._twist = publisher(node, T.TWIST_CMD)
        self._gripper = publisher(node, T.GRIPPER_CMD)
        self._target_width_m: float | None = None
        subscription(node, T.TCP_POSE, self._on_pose)
        subscription(node, T.GRIPPER_STATE, self._on_gripper)
        for side in T.PAD_SIDES:
            subscription(node, T.pad_topics(side).contact, lambda m, s=side: self._on_contact(s, m))

    def _on_pose(self, msg) -> None:  # noqa: ANN001
        self.state.tcp_position_m, self.state.tcp_quat_xyzw = geometry.msg_to_pose(msg)
        self.state.tcp_stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.state.states_received += 1

    def _on_gripper(self, msg) -> None:  # noqa: ANN001
        self.state.gripper_width_m = float(geometry.msg_to_joint_state(msg, [T.GRIPPER_JOINT]).position[0])

    def _on_contact(self, side: str, msg) -> None:  # noqa: ANN001
        self.state.pad_normal_force_n[side] = geometry.wrench_msg_to_contact(msg)[0]

    def spin_until(self, condition: Any, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not condition() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
        return bool(condition())

    def wait_ready(self, timeout_s: float = 20.0) -> bool:
        """Until the cell's command subscribers have matched our publishers."""
        ok = self.spin_until(lambda: self._twist.get_subscription_count() > 0, timeout_s)
        return ok and self.spin_until(lambda: self._gripper.get_subscription_count() > 0, timeout_s)

    def step(self, action7: np.ndarray, wait: bool = True, timeout_s: float = 20.0) -> bool:
        """Send one control step {ax, ay, az, arx, ary, arz, ac}; with ``wait``, until its state arrives."""
        action = np.asarray(action7, dtype=float)
        if action.shape != (7,) or not np.isfinite(action).all():
            raise ValueError(f"action must be 7 finite numbers, got {action7!r}")
        if action[6] != 0.0:
            base = self._target_width_m if self._target_width_m is not None else self.state.gripper_width_m
            if base is None:
                raise RuntimeError("gripper width not known yet: step once with ac = 0 first")
            self._target_width_m = float(base + action[6])
            self._gripper.publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [self._target_width_m]))
        linear, angular = action_to_twist(action[:6], self.control_dt_s, self.tcp_offset_m)
        seen = self.state.states_received
        self._twist.publish(geometry.twist_to_msg(linear, angular, T.TOOL0_FRAME))
        return not wait or self.spin_until(lambda: self.state.states_received > seen, timeout_s)

    def reset(self, task: str, seed: int, timeout_s: float = 30.0) -> semantic.EpisodeEvent:
        """Reset the simulated cell; returns its reset_done event."""
        from std_srvs.srv import Trigger

        params = self.node.create_client(SetParameters, f"/{T.SIM_ROBOT_NODE}/set_parameters")
        trigger = self.node.create_client(T.SIM_RESET.srv_class, T.SIM_RESET.name)
        for client in (params, trigger):
            if not client.wait_for_service(timeout_sec=timeout_s):
                raise TimeoutError(f"service {client.srv_name} not available")
        values = [
            Parameter("task", value=task).to_parameter_msg(),
            Parameter("seed", value=int(seed)).to_parameter_msg(),
        ]
        future = params.call_async(SetParameters.Request(parameters=values))
        if not self.spin_until(future.done, timeout_s) or not all(r.successful for r in future.result().results):
            raise RuntimeError(f"could not set task/seed on {T.SIM_ROBOT_NODE}")
        seen = self.state.states_received
        future = trigger.call_async(Trigger.Request())
        if not self.spin_until(future.done, timeout_s) or not future.result().success:
            raise RuntimeError(f"reset failed: {future.result().message if future.done() else 'timeout'}")
        self.spin_until(lambda: self.state.states_received > seen, timeout_s)
        self._target_width_m = None
        return semantic.decode(future.result().message, expected=semantic.EpisodeEvent)
