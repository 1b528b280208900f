"""tf2_msgs generated with the PyPI rosidl generators (interfaces/build.sh, run by `make venv`): TFMessage
crosses DDS on /tf, and viewer_node forwards /tf to Foxglove with its ros2msg schema."""

from __future__ import annotations

import json
import os
import re
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
try:
    from tf2_msgs.msg import TFMessage
except ImportError:
    attempted = (Path(sys.prefix) / "rosidl").is_dir()
    if os.environ.get("CI") and attempted:
        raise  # the build ran and its result does not import: that is a failure, not a skip
    pytest.skip("tf2_msgs not built here (interfaces/build.sh)", allow_module_level=True)


def _tf(child: str, x_m: float) -> TFMessage:
    from geometry_msgs.msg import TransformStamped

    transform = TransformStamped()
    transform.header.frame_id, transform.child_frame_id = "base", child
    transform.header.stamp.sec = 7
    transform.transform.translation.x, transform.transform.rotation.w = x_m, 1.0
    return TFMessage(transforms=[transform])


def test_tf_message_crosses_dds(ros_domain: int) -> None:
    from graph.harness import Probe
    from rclpy.qos import QoSProfile

    probe = Probe("tf_probe")
    try:
        got: list[TFMessage] = []
        sub = probe.node.create_subscription(TFMessage, "/tf", got.append, QoSProfile(depth=100))
        pub = probe.node.create_publisher(TFMessage, "/tf", QoSProfile(depth=100))
        probe.wait_matched([sub], 10)
        assert probe.spin_until(lambda: (pub.publish(_tf("tool0", 0.25)), bool(got))[1], 10)
        transform = got[0].transforms[0]
        assert (transform.header.frame_id, transform.child_frame_id, transform.transform.translation.x) == (
            "base", "tool0", 0.25)
    finally:
        probe.close()


def test_viewer_forwards_tf(ros_processes, ros_domain: int) -> None:  # noqa: ANN001
    from graph.harness import Probe
    from rclpy.qos import QoSProfile
    from rclpy.serialization import deserialize_message
    from websockets.sync.client import connect

    argv = [sys.executable, "-u", "-m", "vtdp_ros.nodes.viewer_node", "--ros-args", "-p", "port:=0"]
    proc = ros_processes.start(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    port = None
    deadline = time.monotonic() + 90
    while port is None and time.monotonic() < deadline:
        line = proc.stdout.readline()
        assert line or proc.poll() is None, f"viewer_node exited {proc.returncode}"
        if match := re.search(r"viewer: foxglove ws://127\.0\.0\.1:(\d+)", line):
            port = int(match.group(1))
    assert port, "viewer_node never reported its port"
    probe = Probe("tf_viewer_probe")
    try:
        pub = probe.node.create_publisher(TFMessage, "/tf", QoSProfile(depth=100))
        with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                     open_timeout=20) as ws:
            channels: dict[str, dict] = {}
            while "/tf" not in channels or "/tf_static" not in channels:
                message = json.loads(ws.recv(timeout=20))
                if message.get("op") == "advertise":
                    channels.update({c["topic"]: c for c in message["channels"]})
            assert (channels["/tf"]["schemaName"], channels["/tf"]["encoding"]) == ("tf2_msgs/msg/TFMessage", "cdr")
            assert "MSG: geometry_msgs/TransformStamped" in channels["/tf"]["schema"]
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 9, "channelId": channels["/tf"]["id"]}]}))
            payload = None
            end = time.monotonic() + 30
            while payload is None and time.monotonic() < end:
                pub.publish(_tf("camera_link", 0.5))
                probe.spin_for(0.05)
                try:
                    frame = ws.recv(timeout=0.3)
                except TimeoutError:
                    continue
                if isinstance(frame, bytes) and frame[0] == 0x01 and struct.unpack_from("<I", frame, 1)[0] == 9:
                    payload = frame[13:]
        assert payload is not None, "no /tf message reached the websocket client"
        assert deserialize_message(payload, TFMessage).transforms[0].child_frame_id == "camera_link"
    finally:
        probe.close()
