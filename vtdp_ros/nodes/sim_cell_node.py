"""sim_cell_node: sim_robot + sim_tactile + sim_depth_camera over ONE SimWorld in one executor."""

from __future__ import annotations

from rclpy.node import Node

from vtdp_ros.nodes.sim_depth_camera_node import SimDepthCameraNode
from vtdp_ros.nodes.sim_robot_node import SimRobotNode
from vtdp_ros.nodes.sim_tactile_node import SimTactileNode


def build() -> list[Node]:
    """The three simulated drivers sharing the robot node's world."""
    robot = SimRobotNode()
    return [robot, SimTactileNode(robot), SimDepthCameraNode(robot)]


def main(argv: list[str] | None = None) -> int:
    from vtdp_ros.nodes.common import run_main

    # One executor thread. (Two, with the camera in its own callback group, measured worse here:
    # camera 19 Hz vs 25 Hz, latency p50 39 ms vs 26 ms; the world lock in SimCellCore allows it.)
    return run_main(build, argv, threads=1)


if __name__ == "__main__":
    raise SystemExit(main())
