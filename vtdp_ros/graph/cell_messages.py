"""The sim cell's state and sensor readings as contract messages, built in one place.

The sim nodes publish these messages and the demo recorder (vtdp_ros.datagen) writes the same ones into
bags, so a recorded episode and a live graph carry identical topics, frames and stamps.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from msgs_py import geometry, images, pointcloud2
from msgs_py import topics as T
from vtdp_ros.graph.cell import RobotState

TACTILE_KINDS = ("points", "depth", "contact", "pose")  # the fields of msgs_py.topics.pad_topics(side)


def robot_state_messages(state: RobotState, stamp_ns: int) -> dict[str, Any]:
    """{topic name: message}: joint states, TCP pose, F/T wrench, gripper state."""
    return {
        T.JOINT_STATES.name: geometry.joint_state_to_msg(
            state.joint_names, state.joint_positions_rad, state.joint_velocities_rad_s, stamp_ns=stamp_ns),
        T.TCP_POSE.name: geometry.pose_to_msg(state.tcp_position_m, state.tcp_quat_xyzw, T.BASE_FRAME, stamp_ns),
        T.FT_WRENCH.name: geometry.wrench_to_msg(state.force_tool0_n, state.torque_tool0_nm, T.TOOL0_FRAME, stamp_ns),
        T.GRIPPER_STATE.name: geometry.joint_state_to_msg([T.GRIPPER_JOINT], [state.gripper_width_m],
                                                          stamp_ns=stamp_ns),
    }


def tactile_messages(reading: Any, stamp_ns: int, depth_image: bool = True) -> dict[str, Any]:
    """{kind: message} of one pad's reading (kinds as in TACTILE_KINDS; "depth" only with depth_image)."""
    frame = T.pad_frame(reading.pad_name)
    position, quat = reading.pad_pose_base
    messages = {"points": pointcloud2.xyz_to_msg(reading.points_pad, frame, stamp_ns)}
    if depth_image:
        messages["depth"] = images.image_to_msg(reading.depth_image.astype("float32"), "32FC1", frame, stamp_ns)
    messages["contact"] = geometry.contact_to_wrench_msg(
        reading.normal_force_n, reading.shear_force_n, reading.torque_nm, frame, stamp_ns)
    messages["pose"] = geometry.pose_to_msg(position, quat, T.BASE_FRAME, stamp_ns)  # last, as the nodes always did
    return messages


def camera_extrinsic_message(base_camera: np.ndarray, stamp_ns: int) -> Any:
    """The camera's pose in the base frame (PoseStamped) from the 4x4 T_base_camera."""
    quat = Rotation.from_matrix(base_camera[:3, :3]).as_quat()
    return geometry.pose_to_msg(base_camera[:3, 3], quat, T.BASE_FRAME, stamp_ns)


def camera_points_message(frame: Any, stamp_ns: int) -> Any:
    """The D415 x,y,z,rgb cloud in camera_depth_optical_frame (realsense-ros layout)."""
    valid = frame.depth_mm.reshape(-1) > 0
    rgb = frame.rgb.reshape(-1, 3)[valid]
    return pointcloud2.xyz_fields_to_msg(frame.points_camera, {"rgb": pointcloud2.pack_rgb(rgb)},
                                         T.CAMERA_DEPTH_FRAME, stamp_ns)
