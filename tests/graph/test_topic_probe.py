"""The launcher's topic probe hears best-effort sensor publishers (realsense-ros with SENSOR_DATA QoS)."""

import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from launch_scripts.topic_probe import TopicProbe
from msgs_py import topics as T


def test_a_best_effort_camera_is_alive_and_a_silent_topic_is_missing(ros_domain: int) -> None:
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("fake_realsense", context=context)
    sensor_data = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    publisher = node.create_publisher(Image, T.CAMERA_DEPTH.name, sensor_data)
    probe = TopicProbe([T.CAMERA_DEPTH, T.CAMERA_COLOR])
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not probe.alive(T.CAMERA_DEPTH):
            publisher.publish(Image(encoding="16UC1", height=1, width=1, step=2, data=[0, 0]))
            probe.spin_once(0.05)
        assert probe.alive(T.CAMERA_DEPTH), "a best-effort publisher was not heard"
        assert T.CAMERA_DEPTH.name in probe.best_effort
        assert [s.name for s in probe.missing()] == [T.CAMERA_COLOR.name]   # no publisher: still missing
    finally:
        probe.close()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
