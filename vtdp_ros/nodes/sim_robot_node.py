"""sim_robot_node: owns the physics; UR-driver-like state topics, /clock (lockstep only), twist + gripper commands.

Modes (parameter ``mode``): ``lockstep`` runs one control step per TwistStamped command and stamps
everything with sim time; ``realtime`` steps at the control rate with the newest command (stale ->
hold) and stamps with the node clock, as a hardware driver does. Reset: set the ``task`` and
``seed`` parameters, then call the std_srvs/Trigger service ``/sim/reset``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from msgs_py import geometry, semantic
from msgs_py import topics as T
from msgs_py.errors import MessageFormatError
from msgs_py.stamps import ns_to_time, seconds_to_ns
from vtdp_ros.graph.cell import SimCellCore, StepReport
from vtdp_ros.graph.cell_messages import robot_state_messages
from vtdp_ros.graph.config import load_safety
from vtdp_ros.graph.safety import ProtectiveStopLatch
from vtdp_ros.nodes.common import declare, diagnostics, diagnostics_publisher, now_ns, publisher, subscription

StepListener = Callable[[float, bool], None]  # (sim_time_s, force_publish)


class SimRobotNode(Node):
    def __init__(self, world=None) -> None:  # noqa: ANN001 - sim_bridge SimWorld (created when None)
        super().__init__(T.SIM_ROBOT_NODE)
        p = declare(self, {"mode": "realtime", "safety_config": "config/safety.yaml", "task": "", "seed": 0,
                           "publish_privileged": False})
        if world is None:
            from sim_bridge.world import SimWorld

            world = SimWorld(seed=int(p["seed"]))
        self.core = SimCellCore(world, load_safety(p["safety_config"]), p["mode"])
        self.lockstep = self.core.mode == "lockstep"
        self.listeners: list[StepListener] = []
        specs = (T.JOINT_STATES, T.TCP_POSE, T.FT_WRENCH, T.GRIPPER_STATE)
        self._pubs = {s.name: publisher(self, s, deep=self.lockstep) for s in specs}
        # /clock only where the stamps are sim time: in real-time mode they are wall time (now_ns), and a
        # /clock beside them would make use_sim_time subscribers disagree with the stamps they receive
        self._clock_pub = publisher(self, T.CLOCK, qos="record") if self.lockstep else None
        # SIM ONLY privileged ground truth (vtdp_ros/graph/privileged.py) for skill_executor_node; off by default
        self._privileged_pub = publisher(self, T.PRIVILEGED_STATE) if p["publish_privileged"] else None
        self._events_pub = publisher(self, T.EPISODE_EVENTS)
        self._diag_pub = diagnostics_publisher(self)
        self.rejected = 0
        self._last_flags: set[str] = set()
        self.protective_stop = ProtectiveStopLatch()
        subscription(self, T.TWIST_CMD, self._on_twist)
        self._gripper_sub = subscription(self, T.GRIPPER_CMD, self._on_gripper)
        self.create_service(T.SIM_RESET.srv_class, T.SIM_RESET.name, self._on_reset)
        if not self.lockstep:
            self.create_timer(self.core.control_dt_s, self._on_control_timer)
        self.get_logger().info(f"sim_robot up: mode={self.core.mode}, control {1 / self.core.control_dt_s:.0f} Hz")

    def stamp_ns(self) -> int:
        return seconds_to_ns(self.core.world.sim_time_s) if self.lockstep else now_ns(self)

    # ---- commands -----------------------------------------------------------------------------
    def _on_twist(self, msg) -> None:  # noqa: ANN001
        try:
            if msg.header.frame_id not in (T.TOOL0_FRAME, ""):
                raise MessageFormatError("header.frame_id", f"expected '{T.TOOL0_FRAME}', got '{msg.header.frame_id}'")
            linear, angular = geometry.msg_to_twist(msg)
        except MessageFormatError as error:
            self._reject(error)
            return
        linear, angular = self.protective_stop.hold_if_latched(linear, angular)
        if self.lockstep:
            self._take_pending_gripper()
            self._after_step(self.core.step_command(linear, angular, on_substep=self._on_substep))
        else:
            self.core.feed_realtime(linear, angular, time.monotonic())

    def _take_pending_gripper(self) -> None:
        """Lockstep: a gripper target sent just before this step's twist applies to this step, even
        when the executor picked the twist first."""
        sub = self._gripper_sub
        with sub.handle:
            while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                self._on_gripper(taken[0])

    def _on_gripper(self, msg) -> None:  # noqa: ANN001
        try:
            data = geometry.msg_to_joint_state(msg, expected_names=[T.GRIPPER_JOINT])
        except MessageFormatError as error:
            self._reject(error)
            return
        self.core.set_gripper_target(float(data.position[0]))

    def _reject(self, error: Exception) -> None:
        self.rejected += 1
        self.get_logger().warning(f"rejected command: {error}")

    def _on_control_timer(self) -> None:
        self._after_step(self.core.step_realtime(time.monotonic()))

    # ---- publishing ---------------------------------------------------------------------------
    def _on_substep(self, sim_time_s: float) -> None:
        for listener in self.listeners:  # sensors publish when due in sim time
            listener(sim_time_s, False)

    def _after_step(self, report: StepReport | None, force: bool = False) -> None:
        self.publish_state()
        if force:
            for listener in self.listeners:
                listener(self.core.world.sim_time_s, True)
        event = getattr(self.core.world, "protective_stop_event", None)
        newly_stopped = self.protective_stop.update(None if event is None else event.to_dict())
        if newly_stopped:
            self.get_logger().error(self.protective_stop.diagnostic_status()[2])
        flags = set(report.flags) if report else set()
        if self.protective_stop.latched:
            flags.add(ProtectiveStopLatch.FLAG)
            if report is not None and ProtectiveStopLatch.FLAG not in report.flags:
                report.flags.append(ProtectiveStopLatch.FLAG)  # the step result says it too
        if flags != self._last_flags or newly_stopped:
            self._last_flags = flags
            level = ("error" if ProtectiveStopLatch.FLAG in flags
                     else "warn" if any(f.startswith(("contact", "stale")) for f in flags) else "ok")
            status = ("command_safety", level, ",".join(sorted(flags)) or "nominal", {"rejected": self.rejected})
            statuses = [status, self.protective_stop.diagnostic_status()]
            self._diag_pub.publish(diagnostics(self, self.stamp_ns(), statuses))

    def publish_state(self) -> None:
        s = self.core.robot_state()
        stamp = self.stamp_ns()
        if self._clock_pub is not None:
            self._clock_pub.publish(Clock(clock=ns_to_time(seconds_to_ns(s.sim_time_s))))
        for topic, msg in robot_state_messages(s, stamp).items():
            self._pubs[topic].publish(msg)
        if self._privileged_pub is not None:
            from std_msgs.msg import String

            from vtdp_ros.graph.privileged import encode, privileged_state

            self._privileged_pub.publish(String(data=encode(privileged_state(self.core.world))))

    def _on_reset(self, request, response):  # noqa: ANN001, ANN201
        task = str(self.get_parameter("task").value)
        seed = int(self.get_parameter("seed").value)
        try:
            self.core.reset(task, seed)
            self.protective_stop.reset()  # world.reset re-enabled the robot
        except Exception as error:  # a task that fails to build must not take the cell down
            response.success, response.message = False, f"reset failed: {error}"
            self.get_logger().error(response.message)
            return response
        self._after_step(None, force=True)
        event = semantic.EpisodeEvent("reset_done", episode_id="", task=task, seed=seed)
        self._events_pub.publish(semantic.encode(event))
        response.success, response.message = True, semantic.encode(event).data
        return response


def main(argv: list[str] | None = None) -> int:
    """Standalone robot (its own SimWorld; sim_cell_node composes it with the sensors)."""
    from vtdp_ros.nodes.common import run_main

    return run_main(lambda: [SimRobotNode()], argv)


if __name__ == "__main__":
    raise SystemExit(main())
