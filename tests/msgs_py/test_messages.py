"""Image, CameraInfo, JointState, Pose/Wrench/Twist and semantic JSON conversions and their errors."""

from __future__ import annotations

import numpy as np
import pytest
from std_msgs.msg import String

from msgs_py import geometry as g
from msgs_py import images as im
from msgs_py import semantic as sem
from msgs_py import topics
from msgs_py.errors import MessageFormatError
from msgs_py.stamps import ns_to_time, time_to_ns


@pytest.mark.parametrize(
    ("encoding", "array"),
    [
        ("16UC1", np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000),
        ("32FC1", np.linspace(0, 0.003, 20, dtype=np.float32).reshape(4, 5)),
        ("rgb8", np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)),
    ],
)
def test_image_round_trip(encoding: str, array: np.ndarray) -> None:
    msg = im.image_to_msg(array, encoding, "cam", 5)
    assert msg.encoding == encoding and msg.header.frame_id == "cam"
    back = im.msg_to_image(msg, expected_encoding=encoding)
    np.testing.assert_array_equal(back, array)
    assert back.dtype == array.dtype


def test_image_with_padded_step() -> None:
    msg = im.image_to_msg(np.arange(6, dtype=np.uint16).reshape(2, 3), "16UC1", "c")
    rows = np.frombuffer(bytes(msg.data), np.uint8).reshape(2, 6)
    msg.step = 8
    msg.data = np.concatenate([rows, np.zeros((2, 2), np.uint8)], axis=1).tobytes()
    np.testing.assert_array_equal(im.msg_to_image(msg), np.arange(6).reshape(2, 3))


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda m: setattr(m, "encoding", "yuv422"), "encoding"),
        (lambda m: setattr(m, "step", 2), "step"),
        (lambda m: setattr(m, "data", bytes(m.data)[:-2]), "data"),
        (lambda m: setattr(m, "height", 3), "data"),
    ],
)
def test_malformed_image(mutate: object, field: str) -> None:
    msg = im.image_to_msg(np.zeros((2, 3), np.uint16), "16UC1", "c")
    mutate(msg)  # type: ignore[operator]
    with pytest.raises(MessageFormatError) as info:
        im.msg_to_image(msg)
    assert field in info.value.field


def test_image_wrong_expected_encoding() -> None:
    msg = im.image_to_msg(np.zeros((2, 3), np.float32), "32FC1", "c")
    with pytest.raises(MessageFormatError, match="encoding"):
        im.msg_to_image(msg, expected_encoding="16UC1")


def test_camera_info_round_trip_and_bad_k() -> None:
    intrinsics = im.Intrinsics(306.0, 307.0, 212.0, 120.0, 424, 240)
    msg = im.camera_info_from_intrinsics(intrinsics, topics.CAMERA_DEPTH_FRAME)
    assert im.intrinsics_from_camera_info(msg) == intrinsics
    assert msg.p[0] == 306.0 and msg.distortion_model == "plumb_bob"
    msg.k = [0.0] * 9
    with pytest.raises(MessageFormatError, match="'k'"):
        im.intrinsics_from_camera_info(msg)


def test_joint_state_reorders_and_validates() -> None:
    names = list(topics.UR_JOINT_NAMES)
    msg = g.joint_state_to_msg(names[::-1], np.arange(6.0), np.ones(6), stamp_ns=7)
    data = g.msg_to_joint_state(msg, expected_names=names)
    np.testing.assert_array_equal(data.position, np.arange(6.0)[::-1])
    assert data.names == names and data.stamp_ns == 7 and data.effort.size == 0
    msg.velocity = [1.0, 2.0]
    with pytest.raises(MessageFormatError, match="velocity"):
        g.msg_to_joint_state(msg)
    with pytest.raises(MessageFormatError, match="name"):
        g.msg_to_joint_state(g.joint_state_to_msg(["a"], [0.0]), expected_names=["b"])
    with pytest.raises(MessageFormatError, match="position"):
        g.msg_to_joint_state(g.joint_state_to_msg(["a"], [np.nan]))


def test_pose_wrench_twist_round_trips_and_errors() -> None:
    pose = g.pose_to_msg([0.1, 0.2, 0.3], [0, 0, 0, 1], topics.BASE_FRAME, 10)
    position, quat = g.msg_to_pose(pose)
    np.testing.assert_allclose(position, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(quat, [0, 0, 0, 1])
    pose.pose.orientation.w = 2.0
    with pytest.raises(MessageFormatError, match="orientation"):
        g.msg_to_pose(pose)
    wrench = g.contact_to_wrench_msg(3.0, [0.5, -0.25], 0.01, topics.pad_frame("left"))
    normal, shear, torque = g.wrench_msg_to_contact(wrench)
    assert (normal, torque) == (3.0, 0.01) and shear.tolist() == [0.5, -0.25]
    wrench.wrench.force.x = float("nan")
    with pytest.raises(MessageFormatError, match="wrench.force"):
        g.msg_to_wrench(wrench)
    twist = g.twist_to_msg([0.01, 0, 0], [0, 0, 0.1], topics.TOOL0_FRAME)
    linear, angular = g.msg_to_twist(twist)
    assert linear.tolist() == [0.01, 0, 0] and angular.tolist() == [0, 0, 0.1]
    twist.twist.angular.z = float("inf")
    with pytest.raises(MessageFormatError, match="twist.angular"):
        g.msg_to_twist(twist)


def test_stamps() -> None:
    assert time_to_ns(ns_to_time(3_000_000_123)) == 3_000_000_123


def test_semantic_round_trips() -> None:
    plan = sem.SkillPlan("p1", "stack the cube", [sem.SkillStep("grasp", {"force_n": 5.0})], task="OS")
    assert sem.decode(sem.encode(plan), expected=sem.SkillPlan) == plan
    event = sem.EpisodeEvent("start", "ep1", task="OS", seed=3)
    assert sem.decode(sem.encode(event)) == event
    status = sem.SkillStatus("p1", 0, "grasp", "running")
    assert sem.decode(sem.encode(status).data) == status
    request = sem.TaskRequest("OS", seed=2)
    assert sem.decode(sem.encode(request)) == request


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("not json", "data"),
        ("[1]", "data"),
        ('{"kind": "nope", "version": 1}', "kind"),
        ('{"kind": "task_request", "version": 99, "task": "OS"}', "version"),
        ('{"kind": "task_request", "version": 1}', "task"),
        ('{"kind": "task_request", "version": 1, "task": "OS", "seed": "3"}', "seed"),
        ('{"kind": "task_request", "version": 1, "task": "OS", "bogus": 1}', "bogus"),
        (
            '{"kind": "skill_status", "version": 1, "plan_id": "p", "step_index": 0, "skill": "g", "state": "x"}',
            "state",
        ),
        (
            '{"kind": "skill_plan", "version": 1, "plan_id": "p", "instruction": "i", "steps": [{"params": {}}]}',
            "steps[0].skill",
        ),
    ],
)
def test_semantic_validation_names_the_field(text: str, field: str) -> None:
    with pytest.raises(MessageFormatError) as info:
        sem.decode(String(data=text))
    assert info.value.field == field


def test_semantic_expected_kind() -> None:
    with pytest.raises(MessageFormatError, match="kind"):
        sem.decode(sem.encode(sem.TaskRequest("OS")), expected=sem.SkillPlan)


def test_contract_is_complete_and_unique() -> None:
    specs = topics.all_topics()
    names = [s.name for s in specs]
    assert len(names) == len(set(names))
    for spec in specs:
        assert spec.qos in topics.QOS
        assert spec.msg_class.__name__ == spec.msg_type.split("/")[-1]
        topics.qos_profile(spec.qos)
    assert topics.CAMERA_POINTS.frame_id == "camera_depth_optical_frame"
    assert topics.TWIST_CMD.frame_id == "tool0"
    assert topics.topic_by_name("/gelsight/right/points").frame_id == "gelsight_right_pad"
    with pytest.raises(KeyError):
        topics.topic_by_name("/nope")


def test_header_from_cdr_matches_full_deserialization() -> None:
    from rclpy.serialization import serialize_message

    from msgs_py import pointcloud2
    from msgs_py.stamps import header_from_cdr

    msg = pointcloud2.xyz_to_msg(np.ones((10, 3)), "camera_depth_optical_frame", 12_345_678_901)
    assert header_from_cdr(serialize_message(msg)) == (12_345_678_901, "camera_depth_optical_frame")
    with pytest.raises(MessageFormatError, match="header"):
        header_from_cdr(b"\x00\x01\x00\x00")
