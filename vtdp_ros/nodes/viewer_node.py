"""viewer_node: the cell live in Foxglove (foxglove-sdk WebSocket server).

Streams the policy clouds, the tactile clouds, the camera images, the tactile depth images and the plan
status. Sensor messages are forwarded as they arrive on ROS (raw CDR bytes, never decoded, with their
ros2msg schema), so Foxglove's 3D / Image panels show them natively; the semantic JSON topics (plan,
skill status, planner status, episode events) go out as JSON objects. Poses (TCP, pads, the camera
extrinsic) become foxglove.FrameTransform messages on ``/vtdp/viewer/transforms`` so the 3D panel can
place every frame in ``base`` without tf2_msgs (the wheels lack it); where interfaces/build.sh installed it,
the vendors' /tf and /tf_static are forwarded as well.

Parameters: ``host`` (127.0.0.1: loopback only; another address exposes the stream to the network),
``port`` (8765; 0 = any free port), ``topics`` (contract keys or ``group:<name>``), ``gelsight_images``
(also the real GelSight Mini camera images), ``max_rate_hz`` (per channel; 0 = every message),
``camera_pose_base`` (x, y, z, qx, qy, qz, qw of the depth optical frame in base, when no extrinsics
topic is published), ``forward_tf`` (the vendors' /tf and /tf_static too, where tf2_msgs is installed),
``sensor_qos`` (best_effort: sensor streams from reliable and SENSOR_DATA publishers alike; or reliable).
The bound address is logged as ``viewer: foxglove ws://HOST:PORT``.

    ros2 run vtdp_ros viewer_node --ros-args -p port:=8765
    .venv/bin/python -m vtdp_ros.nodes.viewer_node          # from a checkout
"""

from __future__ import annotations

import json
import os
import re
import sys
import time
from pathlib import Path
from typing import Any

from rclpy.node import Node

from msgs_py import topics as T
from sim_bridge import validation as v
from vtdp_ros.nodes.common import declare, subscription

DEFAULT_TOPICS = [
    "policy_visual", "policy_tactile",
    "gelsight_left_points", "gelsight_right_points", "gelsight_left_depth", "gelsight_right_depth",
    "camera_color", "camera_depth",
    "skill_plan", "skill_status", "planner_status", "episode_events",
]
TRANSFORM_TOPIC = "/vtdp/viewer/transforms"
TF_TYPE = "tf2_msgs/msg/TFMessage"
_BUILTINS = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
             "int64", "uint64", "string", "wstring"}
_SEPARATOR = "=" * 80


class MessageDefinitionError(ValueError):
    """A ROS message type's .msg file is not installed anywhere searched (the message names the places)."""


def _share_dirs() -> list[Path]:
    """share/ folders holding the ROS interface packages: the sourced workspaces, then the venv's wheels."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [sys.prefix]
    return [Path(prefix) / "share" for prefix in prefixes]


def _msg_file(package: str, name: str) -> Path:
    tried = []
    for share in _share_dirs():
        path = share / package / "msg" / f"{name}.msg"
        if path.is_file():
            return path
        tried.append(str(path))
    raise MessageDefinitionError(f"{package}/msg/{name}: no .msg file in {', '.join(tried)}")


def ros2msg_definition(ros_type: str) -> str:
    """The ros2msg schema text of ``pkg/msg/Type`` as rosbag2 writes it into MCAP: the type's .msg, then
    each nested type once (``MSG: pkg/Type`` after a line of 80 '=')."""
    package, _, name = ros_type.split("/")
    text, seen, order = _msg_file(package, name).read_text(), {f"{package}/{name}"}, []
    pending = [(package, text)]
    while pending:
        owner, body = pending.pop(0)
        for nested in _nested_types(owner, body):
            if nested not in seen:
                seen.add(nested)
                nested_pkg, nested_name = nested.split("/")
                nested_text = _msg_file(nested_pkg, nested_name).read_text()
                order.append((nested, nested_text))
                pending.append((nested_pkg, nested_text))
    parts = [text.rstrip("\n")] + [f"{_SEPARATOR}\nMSG: {nested}\n{body.rstrip(chr(10))}" for nested, body in order]
    return "\n".join(parts) + "\n"


def _nested_types(package: str, body: str) -> list[str]:
    """'pkg/Type' of every field whose type is a message (builtins, and so every constant, skipped)."""
    out = []
    for raw in body.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]
        base = re.sub(r"\[.*\]$", "", field_type)
        base = re.sub(r"<=\d+$", "", base)
        if base in _BUILTINS:
            continue
        if base == "Header":
            out.append("std_msgs/Header")
        elif "/" in base:
            pkg, *_, type_name = base.split("/")
            out.append(f"{pkg}/{type_name}")
        else:
            out.append(f"{package}/{base}")
    return out


def check_parameters(p: dict[str, Any]) -> dict[str, Any]:
    """The checked parameters (one ValueError naming the parameter on a bad value)."""
    where = "viewer_node parameter"
    host = v.text(p["host"], f"{where} host")
    if not host:
        raise v.ConfigError(f"{where} host: expected an address to bind (127.0.0.1 for loopback only)")
    port = v.integer(p["port"], f"{where} port", ge=0)
    if port > 65535:
        raise v.ConfigError(f"{where} port: expected 0..65535, got {port}")
    keys = v.string_list(p["topics"], f"{where} topics")
    try:
        specs = T.resolve_topics(keys)
    except KeyError as error:
        raise v.ConfigError(f"{where} topics: {error.args[0]}") from None
    rate = v.number(p["max_rate_hz"], f"{where} max_rate_hz", ge=0)
    pose = list(p["camera_pose_base"])
    if len(pose) not in (1, 7):
        raise v.ConfigError(f"{where} camera_pose_base: expected 7 numbers (x y z qx qy qz qw) or [0.0] (none), "
                            f"got {len(pose)}")
    pose = v.number_list(pose, f"{where} camera_pose_base")
    return {"host": host, "port": port, "specs": specs, "max_rate_hz": rate, "camera_pose_base": pose,
            "gelsight_images": v.boolean(p["gelsight_images"], f"{where} gelsight_images"),
            "forward_tf": v.boolean(p["forward_tf"], f"{where} forward_tf"),
            "sensor_qos": v.text(p["sensor_qos"], f"{where} sensor_qos", choices=("best_effort", "reliable"))}


class ViewerNode(Node):
    def __init__(self) -> None:
        super().__init__("viewer")
        p = check_parameters(declare(self, {
            "host": "127.0.0.1", "port": 8765, "topics": DEFAULT_TOPICS, "gelsight_images": True,
            "max_rate_hz": 15.0, "camera_pose_base": [0.0], "forward_tf": True, "sensor_qos": "best_effort",
        }))
        import foxglove
        from foxglove.channels import FrameTransformChannel

        specs = list(p["specs"])
        if p["gelsight_images"]:
            specs += [T.pad_image_topic(side) for side in T.PAD_SIDES]
        self.min_period_ns = int(1e9 / p["max_rate_hz"]) if p["max_rate_hz"] > 0 else 0
        self.forwarded: dict[str, int] = {}
        self._last_ns: dict[str, int] = {}
        self.channels: dict[str, Any] = {}
        for spec in specs:
            if spec.msg_type == "std_msgs/msg/String" and spec.semantic:
                self.channels[spec.name] = foxglove.Channel(spec.name, message_encoding="json")
                subscription(self, spec, self._json_forwarder(spec.name))
            else:
                schema = foxglove.Schema(name=spec.msg_type, encoding="ros2msg",
                                         data=ros2msg_definition(spec.msg_type).encode())
                self.channels[spec.name] = foxglove.Channel(spec.name, message_encoding="cdr", schema=schema)
                # newest sample only (a slow viewer must never queue up heavy clouds), best-effort by default:
                # it matches reliable writers and realsense-ros launched with the SENSOR_DATA QoS alike
                qos = T.QosSpec(p["sensor_qos"], "volatile", 1) if spec.qos == "sensor" else T.QOS[spec.qos]
                self.create_subscription(spec.msg_class, spec.name, self._raw_forwarder(spec.name),
                                         T.qos_profile(qos), raw=True)
        self.tf_forwarded = self._forward_tf() if p["forward_tf"] else []
        self.transforms = FrameTransformChannel(TRANSFORM_TOPIC)
        self._static: list[Any] = []
        if len(p["camera_pose_base"]) == 7:
            self._static.append(self._transform(T.CAMERA_DEPTH_FRAME, p["camera_pose_base"], 0))
        pose_specs = [T.TCP_POSE, T.CAMERA_EXTRINSICS] + [T.pad_topics(side).pose for side in T.PAD_SIDES]
        children = {T.TCP_POSE.name: "tcp", T.CAMERA_EXTRINSICS.name: T.CAMERA_DEPTH_FRAME}
        children.update({T.pad_topics(side).pose.name: T.pad_frame(side) for side in T.PAD_SIDES})
        for spec in pose_specs:
            subscription(self, spec, self._pose_forwarder(spec.name, children[spec.name]))
        self.create_timer(1.0, self._republish_static)
        self.server = foxglove.start_server(name="vtdp cell", host=p["host"], port=p["port"])
        if p["host"] not in ("127.0.0.1", "localhost", "::1"):
            self.get_logger().warning(f"viewer bound to {p['host']}: the cell's streams are open to that network")
        print(f"viewer: foxglove ws://{p['host']}:{self.server.port} ({len(self.channels)} channels + "
              f"{TRANSFORM_TOPIC})", flush=True)

    def _forward_tf(self) -> list[str]:
        """The vendors' /tf and /tf_static (UR driver, realsense-ros) as they are, where tf2_msgs is installed
        (the wheels lack it: interfaces/build.sh). Not contract topics: their type is optional here."""
        import foxglove
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        try:
            from tf2_msgs.msg import TFMessage
        except ImportError:
            self.get_logger().info("tf2_msgs not installed (interfaces/build.sh): /tf and /tf_static not forwarded")
            return []
        schema = foxglove.Schema(name=TF_TYPE, encoding="ros2msg", data=ros2msg_definition(TF_TYPE).encode())
        for topic, durability, depth in (("/tf", DurabilityPolicy.VOLATILE, 100),
                                         ("/tf_static", DurabilityPolicy.TRANSIENT_LOCAL, 1)):
            # tf2_ros's broadcaster QoS: reliable; the static one transient-local (a late reader gets it)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                             durability=durability)
            self.channels[topic] = foxglove.Channel(topic, message_encoding="cdr", schema=schema)
            forward = self._raw_forwarder(topic, rate_limited=topic != "/tf_static")
            self.create_subscription(TFMessage, topic, forward, qos, raw=True)
        return ["/tf", "/tf_static"]

    # ---- forwarding ----------------------------------------------------------------------------
    def _due(self, topic: str, rate_limited: bool = True) -> bool:
        """Rate limit per channel, and nothing to do while no client listens."""
        channel = self.channels.get(topic)
        if channel is not None and not channel.has_sinks():
            return False
        now = time.monotonic_ns()
        if (rate_limited and self.min_period_ns
                and now - self._last_ns.get(topic, -self.min_period_ns) < self.min_period_ns):
            return False
        self._last_ns[topic] = now
        self.forwarded[topic] = self.forwarded.get(topic, 0) + 1
        return True

    def _raw_forwarder(self, topic: str, rate_limited: bool = True):  # noqa: ANN202
        def forward(data: bytes) -> None:
            if self._due(topic, rate_limited):
                self.channels[topic].log(bytes(data), log_time=time.time_ns())

        return forward

    def _json_forwarder(self, topic: str):  # noqa: ANN202
        def forward(msg: Any) -> None:
            if not self._due(topic):
                return
            try:
                payload = json.loads(msg.data)
            except ValueError:
                payload = {"unparsed": msg.data}  # still shown: a malformed status is worth seeing
            self.channels[topic].log(payload if isinstance(payload, dict) else {"value": payload},
                                     log_time=time.time_ns())

        return forward

    def _pose_forwarder(self, topic: str, child: str):  # noqa: ANN202
        def forward(msg: Any) -> None:
            if self.transforms.has_sinks():
                p, q = msg.pose.position, msg.pose.orientation
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                self.transforms.log(self._transform(child, [p.x, p.y, p.z, q.x, q.y, q.z, q.w], stamp),
                                    log_time=time.time_ns())

        return forward

    def _transform(self, child: str, pose: list[float], stamp_ns: int) -> Any:
        from foxglove.messages import FrameTransform, Quaternion, Timestamp, Vector3

        return FrameTransform(
            timestamp=Timestamp(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000),
            parent_frame_id=T.BASE_FRAME, child_frame_id=child,
            translation=Vector3(x=pose[0], y=pose[1], z=pose[2]),
            rotation=Quaternion(x=pose[3], y=pose[4], z=pose[5], w=pose[6]))

    def _republish_static(self) -> None:
        # a client that connects later still gets the calibrated camera frame
        for transform in self._static:
            self.transforms.log(transform, log_time=time.time_ns())

    def close(self) -> None:
        self.server.stop()


def main(argv: list[str] | None = None) -> int:
    from vtdp_ros.nodes.common import run_main

    return run_main(lambda: [ViewerNode()], argv)


if __name__ == "__main__":
    sys.exit(main())
