"""sim_depth_camera_node: simulated D415 with realsense-ros topics (depth 16UC1 mm, color rgb8,
camera_info, x,y,z,rgb cloud in camera_depth_optical_frame) plus the latched camera extrinsic. With
``policy_rgb_size_px`` N > 0 (sim datagen: `vtdp datagen --via graph --policy-rgb-px N`) also the colour frame
area-resized to N x N on /vtdp/policy/rgb, the image the in-process recorder writes for the RGB policies.

Shares the SimWorld of sim_robot_node (sim_cell_node). Stamped at capture time.
"""

from __future__ import annotations

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node

from msgs_py import images
from msgs_py import topics as T
from vtdp_ros.graph.cell import SensorSchedule
from vtdp_ros.graph.cell_messages import camera_extrinsic_message, camera_points_message
from vtdp_ros.nodes.common import declare, publisher
from vtdp_ros.nodes.sim_robot_node import SimRobotNode


class SimDepthCameraNode(Node):
    def __init__(self, robot: SimRobotNode) -> None:
        super().__init__("sim_depth_camera")
        world_fps = float(robot.core.world.camera.fps)
        p = declare(self, {"rate_hz": world_fps, "publish_images": True, "policy_rgb_size_px": 0})
        self.robot = robot
        self.publish_images = bool(p["publish_images"])
        self.policy_rgb_size_px = int(p["policy_rgb_size_px"])
        if self.policy_rgb_size_px < 0:
            raise ValueError(f"sim_depth_camera: policy_rgb_size_px must be >= 0, got {self.policy_rgb_size_px}")
        self.schedule = SensorSchedule(float(p["rate_hz"]))
        specs = (T.CAMERA_DEPTH, T.CAMERA_DEPTH_INFO, T.CAMERA_COLOR, T.CAMERA_COLOR_INFO, T.CAMERA_POINTS)
        self._policy_rgb = None
        if self.policy_rgb_size_px:
            from vtdp_ros.policy.dataset import policy_rgb  # the in-process recorder's resize

            self._policy_rgb = policy_rgb
            specs += (T.POLICY_RGB,)
        self._pubs = {s.name: publisher(self, s, deep=robot.lockstep) for s in specs}
        self._extrinsics_pub = publisher(self, T.CAMERA_EXTRINSICS)
        self._extrinsics_sent: np.ndarray | None = None
        self.frames = 0
        if robot.lockstep:
            robot.listeners.append(self._on_sim_step)
        else:
            # own callback group: under a multi-threaded executor it may run beside robot and tactile
            self.create_timer(
                1.0 / float(p["rate_hz"]), self.publish_once, callback_group=MutuallyExclusiveCallbackGroup()
            )

    def _on_sim_step(self, sim_time_s: float, force: bool) -> None:
        if force:
            self.schedule.reset()
        if self.schedule.due(sim_time_s):
            self.publish_once()

    def publish_once(self) -> None:
        frame = self.robot.core.capture_camera()
        stamp = self.robot.stamp_ns()
        k = frame.intrinsics
        intrinsics = images.Intrinsics(k.fx, k.fy, k.cx, k.cy, k.width, k.height)
        if self._extrinsics_sent is None or not np.array_equal(self._extrinsics_sent, frame.T_base_camera):
            self._extrinsics_pub.publish(camera_extrinsic_message(frame.T_base_camera, stamp))
            self._extrinsics_sent = frame.T_base_camera.copy()
        self._pubs[T.CAMERA_POINTS.name].publish(camera_points_message(frame, stamp))
        if self.publish_images:
            self._pubs[T.CAMERA_DEPTH.name].publish(
                images.image_to_msg(frame.depth_mm, "16UC1", T.CAMERA_DEPTH_FRAME, stamp)
            )
            self._pubs[T.CAMERA_COLOR.name].publish(images.image_to_msg(frame.rgb, "rgb8", T.CAMERA_COLOR_FRAME, stamp))
        if self._policy_rgb is not None:
            small = self._policy_rgb(frame.rgb, self.policy_rgb_size_px)
            self._pubs[T.POLICY_RGB.name].publish(images.image_to_msg(small, "rgb8", T.CAMERA_COLOR_FRAME, stamp))
        for spec, frame_id in (
            (T.CAMERA_DEPTH_INFO, T.CAMERA_DEPTH_FRAME),
            (T.CAMERA_COLOR_INFO, T.CAMERA_COLOR_FRAME),
        ):
            self._pubs[spec.name].publish(images.camera_info_from_intrinsics(intrinsics, frame_id, stamp))
        self.frames += 1


def main(argv: list[str] | None = None) -> int:
    """Standalone camera over its own SimWorld (debugging; use sim_cell_node)."""
    from vtdp_ros.nodes.common import run_main

    def build() -> list[Node]:
        robot = SimRobotNode()
        return [robot, SimDepthCameraNode(robot)]

    return run_main(build, argv)


if __name__ == "__main__":
    raise SystemExit(main())
