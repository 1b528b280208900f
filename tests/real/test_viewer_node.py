"""viewer_node: a websocket client on localhost sees the advertised Foxglove channels and receives a policy
cloud (the exact CDR bytes published on ROS), a plan status (as JSON) and a TCP frame transform."""

from __future__ import annotations

import json
import re
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vtdp_ros.nodes.viewer_node import TRANSFORM_TOPIC, ros2msg_definition

REPO = Path(__file__).resolve().parents[2]
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def test_ros2msg_definition_has_each_nested_type_once() -> None:
    text = ros2msg_definition("sensor_msgs/msg/PointCloud2")
    assert text.startswith((Path(sys.prefix) / "share/sensor_msgs/msg/PointCloud2.msg").read_text().rstrip()[:40])
    for nested in ("std_msgs/Header", "sensor_msgs/PointField", "builtin_interfaces/Time"):
        assert text.count(f"\nMSG: {nested}\n") == 1, nested
    assert "MSG: uint8" not in text and "MSG: sensor_msgs/uint32" not in text
    with pytest.raises(ValueError, match="no_such_pkg/msg/Nope: no .msg file"):
        ros2msg_definition("no_such_pkg/msg/Nope")


def _node_argv(*params: str) -> list[str]:
    argv = [sys.executable, "-u", "-m", "vtdp_ros.nodes.viewer_node", "--ros-args"]
    for param in params:
        argv += ["-p", param]
    return argv


@pytest.mark.parametrize("param, says", [("port:=70000", "port: expected 0..65535"),
                                         ("topics:=[no_such_topic]", "unknown topic key 'no_such_topic'"),
                                         ("max_rate_hz:=-1.0", "max_rate_hz"), ("sensor_qos:=fast", "sensor_qos")])
def test_bad_parameter_is_one_error_line(param: str, says: str, ros_domain: int) -> None:
    run = subprocess.run(_node_argv(param), capture_output=True, text=True, timeout=120, cwd=REPO)
    errors = [line for line in run.stderr.splitlines() if "error" in line]
    assert run.returncode == 2 and len(errors) == 1 and says in errors[0], run.stderr[-2000:]


def _wait_port(proc: subprocess.Popen, timeout_s: float) -> int:
    deadline = time.monotonic() + timeout_s
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            raise AssertionError(f"viewer_node exited {proc.returncode}")
        if match := re.search(r"viewer: foxglove ws://127\.0\.0\.1:(\d+)", line):
            return int(match.group(1))
    raise AssertionError("viewer_node never reported its port")


def test_live_stream_over_websocket(ros_processes, ros_domain: int) -> None:
    from graph.harness import Probe
    from websockets.sync.client import connect

    from msgs_py import pointcloud2
    from msgs_py import topics as T
    from msgs_py.stamps import make_header

    proc = ros_processes.start(_node_argv("port:=0", "max_rate_hz:=0.0"), stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    port = _wait_port(proc, 90)
    probe = Probe("viewer_probe")
    try:
        cloud = pointcloud2.xyz_to_msg(np.arange(30, dtype=np.float32).reshape(10, 3) / 100, T.BASE_FRAME,
                                       stamp_ns=123_000_000_456)
        status_text = json.dumps({"step_index": 0, "skill": "grasp", "state": "running"})
        pubs = {spec.name: probe.publisher(spec, wait_for_subscribers_s=20) for spec in (T.SKILL_STATUS, T.TCP_POSE)}
        # the cloud from a best-effort writer (as realsense-ros with SENSOR_DATA): a reliable reader would get nothing
        pubs[T.POLICY_VISUAL.name] = probe.node.create_publisher(
            T.POLICY_VISUAL.msg_class, T.POLICY_VISUAL.name, T.qos_profile(T.QosSpec("best_effort", "volatile", 5)))
        from geometry_msgs.msg import PoseStamped
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import PointCloud2
        from std_msgs.msg import String

        pose = PoseStamped()
        pose.header = make_header(T.BASE_FRAME, 5_000_000_000)
        pose.pose.position.x, pose.pose.orientation.w = 0.4, 1.0
        with connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, open_timeout=20) as ws:
            channels: dict[str, dict] = {}
            deadline = time.monotonic() + 20
            while not {T.POLICY_VISUAL.name, T.SKILL_STATUS.name, TRANSFORM_TOPIC} <= set(channels):
                assert time.monotonic() < deadline, f"advertised only {sorted(channels)}"
                message = json.loads(ws.recv(timeout=20))
                if message.get("op") == "advertise":
                    channels.update({c["topic"]: c for c in message["channels"]})
            visual = channels[T.POLICY_VISUAL.name]
            assert (visual["encoding"], visual["schemaName"], visual["schemaEncoding"]) == (
                "cdr", "sensor_msgs/msg/PointCloud2", "ros2msg")
            assert channels[T.SKILL_STATUS.name]["encoding"] == "json"
            for spec in ("gelsight_left_points", "gelsight_right_depth", "camera_color", "skill_plan"):
                assert T.CONTRACT[spec].name in channels, spec
            wanted = {T.POLICY_VISUAL.name: 1, T.SKILL_STATUS.name: 2, TRANSFORM_TOPIC: 3}
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": sub, "channelId": channels[topic]["id"]} for topic, sub in wanted.items()]}))
            got: dict[int, bytes] = {}
            deadline = time.monotonic() + 30
            while len(got) < 3 and time.monotonic() < deadline:
                pubs[T.POLICY_VISUAL.name].publish(cloud)
                pubs[T.SKILL_STATUS.name].publish(String(data=status_text))
                pubs[T.TCP_POSE.name].publish(pose)
                probe.spin_for(0.05)
                end = time.monotonic() + 0.3
                while time.monotonic() < end:
                    try:
                        frame = ws.recv(timeout=0.1)
                    except TimeoutError:
                        break
                    if isinstance(frame, bytes) and frame[0] == 0x01:  # MessageData: op, sub id, log time, payload
                        (sub,) = struct.unpack_from("<I", frame, 1)
                        got.setdefault(sub, frame[13:])
        assert set(got) == {1, 2, 3}, f"received subscriptions {sorted(got)}"
        # the CDR as published (its padding bytes are unspecified, so compare what they decode to)
        forwarded = deserialize_message(got[1], PointCloud2)
        assert (forwarded.header, forwarded.fields, bytes(forwarded.data)) == (
            cloud.header, cloud.fields, bytes(cloud.data))
        assert json.loads(got[2]) == json.loads(status_text)
        assert b"tcp" in got[3] and b"base" in got[3]  # FrameTransform base -> tcp
    finally:
        probe.close()
