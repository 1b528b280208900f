"""sim_tactile_node: two simulated GelSight Mini pads -> per-pad cloud, 32FC1 depth, contact wrench, pose.

Shares the SimWorld of sim_robot_node (sim_cell_node). Lockstep: publishes after a control step when
due in sim time; real-time: on its own timer at ``rate_hz``.
"""

from __future__ import annotations

from rclpy.node import Node

from msgs_py import topics as T
from vtdp_ros.graph.cell import SensorSchedule
from vtdp_ros.graph.cell_messages import TACTILE_KINDS, tactile_messages
from vtdp_ros.nodes.common import declare, publisher
from vtdp_ros.nodes.sim_robot_node import SimRobotNode


class SimTactileNode(Node):
    def __init__(self, robot: SimRobotNode) -> None:
        super().__init__("sim_tactile")
        p = declare(self, {"rate_hz": 25.0})
        self.robot = robot
        self.schedule = SensorSchedule(float(p["rate_hz"]))
        self._pubs = {}
        for side in T.PAD_SIDES:
            pads = T.pad_topics(side)
            self._pubs[side] = {
                k: publisher(self, getattr(pads, k), deep=robot.lockstep)
                for k in TACTILE_KINDS
            }
        if robot.lockstep:
            robot.listeners.append(self._on_sim_step)
        else:
            self.create_timer(1.0 / float(p["rate_hz"]), self.publish_once)

    def _on_sim_step(self, sim_time_s: float, force: bool) -> None:
        if force:
            self.schedule.reset()
        if self.schedule.due(sim_time_s):
            self.publish_once()

    def publish_once(self) -> None:
        stamp = self.robot.stamp_ns()
        for reading in self.robot.core.tactile():
            pubs = self._pubs[reading.pad_name]
            for kind, msg in tactile_messages(reading, stamp).items():
                pubs[kind].publish(msg)


def main(argv: list[str] | None = None) -> int:
    """Standalone tactile sensors over their own SimWorld (debugging; use sim_cell_node)."""
    from vtdp_ros.nodes.common import run_main

    def build() -> list[Node]:
        robot = SimRobotNode()
        return [robot, SimTactileNode(robot)]

    return run_main(build, argv)


if __name__ == "__main__":
    raise SystemExit(main())
