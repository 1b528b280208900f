"""kinematics_node: the GelSight pad poses on hardware, from /joint_states (UR5 FK) and the gripper width.

In simulation the pad poses come from the physics (sim_tactile_node); on the real cell nothing measures them, so
this node computes them with the same DH model (sim_bridge.kinematics, config/robot.yaml) and the same gripper
geometry as the sim's URDF (sim_bridge.assets: each gel surface sits at +-width/2 along tool0 y, at the TCP's
height, with the pad frame's z = the gel's outward normal). It publishes PoseStamped in ``base`` on
/gelsight/{left,right}/pad_pose, the sim's topics, stamped with the joint state's stamp.

A joint state without the six UR joints is rejected (warning, counted); until a gripper width arrives the pads
are placed at the fully open width and /diagnostics says so (WARN).
"""

from __future__ import annotations

import numpy as np
from rclpy.node import Node
from scipy.spatial.transform import Rotation

from msgs_py import geometry
from msgs_py import topics as T
from msgs_py.errors import MessageFormatError
from sim_bridge.assets import FINGER_SIDE, PAD_ROTATIONS
from sim_bridge.kinematics import DHParameters, forward_kinematics
from vtdp_ros.nodes.common import (
    declare,
    diagnostics,
    diagnostics_publisher,
    now_ns,
    publisher,
    steady_timer,
    subscription,
)
from vtdp_ros.nodes.real_cell_config import positive_parameter

SENSOR_QOS = T.QosSpec("best_effort", "volatile", 5)  # accepts reliable and best-effort joint-state publishers


def pad_poses_base(q_rad: np.ndarray, width_m: float, dh: DHParameters,
                   tcp_offset_m: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{side: (position (3,), quat_xyzw (4,))} of each pad frame in base, for joint angles and opening width."""
    tool0 = forward_kinematics(np.asarray(q_rad, float), dh)
    out = {}
    for side in T.PAD_SIDES:
        pad = np.eye(4)
        pad[:3, :3] = PAD_ROTATIONS[side]
        pad[:3, 3] = [0.0, FINGER_SIDE[side] * width_m / 2.0, tcp_offset_m]
        frame = tool0 @ pad
        out[side] = (frame[:3, 3].copy(), Rotation.from_matrix(frame[:3, :3]).as_quat())
    return out


class KinematicsNode(Node):
    def __init__(self) -> None:
        super().__init__("kinematics")
        p = declare(self, {"diagnostics_period_s": 1.0})
        from sim_bridge.config import load_cell_config

        robot = load_cell_config().robot
        self.dh = DHParameters.from_lists(robot.ur5.dh_d_m, robot.ur5.dh_a_m, robot.ur5.dh_alpha_rad)
        self.tcp_offset_m = float(robot.gripper.tcp_offset_from_tool0_m)
        self.width_max_m = float(robot.gripper.width_max_m)
        self.width_m: float | None = None
        self.published = 0
        self.rejected = 0
        pads = {side: T.pad_topics(side).pose for side in T.PAD_SIDES}
        self._pubs = {side: publisher(self, spec) for side, spec in pads.items()}
        self._diag_pub = diagnostics_publisher(self)
        subscription(self, T.JOINT_STATES, self._on_joints, qos=SENSOR_QOS)
        subscription(self, T.GRIPPER_STATE, self._on_width, qos=SENSOR_QOS)
        diagnostics_period_s = positive_parameter("diagnostics_period_s", p["diagnostics_period_s"])
        steady_timer(self, diagnostics_period_s, self._publish_diagnostics)

    def _on_width(self, msg) -> None:  # noqa: ANN001
        try:
            data = geometry.msg_to_joint_state(msg, expected_names=[T.GRIPPER_JOINT])
        except MessageFormatError as error:
            self.rejected += 1
            self.get_logger().warning(f"rejected gripper state: {error}")
            return
        self.width_m = float(np.clip(data.position[0], 0.0, self.width_max_m))

    def _on_joints(self, msg) -> None:  # noqa: ANN001
        try:
            data = geometry.msg_to_joint_state(msg, expected_names=list(T.UR_JOINT_NAMES))
        except MessageFormatError as error:
            self.rejected += 1
            self.get_logger().warning(f"rejected joint state: {error}")
            return
        width = self.width_max_m if self.width_m is None else self.width_m
        for side, (position, quat) in pad_poses_base(data.position, width, self.dh, self.tcp_offset_m).items():
            self._pubs[side].publish(geometry.pose_to_msg(position, quat, T.BASE_FRAME, data.stamp_ns))
        self.published += 1

    def _publish_diagnostics(self) -> None:
        level, message = ("ok", "pad poses from FK") if self.width_m is not None else (
            "warn", "no gripper width yet: pads placed at the open width")
        values = {"published": self.published, "rejected": self.rejected}
        self._diag_pub.publish(diagnostics(self, now_ns(self), [("pad_poses", level, message, values)]))


def main(argv: list[str] | None = None) -> int:
    from vtdp_ros.nodes.common import run_main

    return run_main(lambda: [KinematicsNode()], argv)


if __name__ == "__main__":
    raise SystemExit(main())
