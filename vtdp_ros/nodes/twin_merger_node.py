"""twin_merger_node: camera cloud + both GelSight clouds -> policy-ready visual (256) and tactile (128)
clouds in base, stamped with their source stamps; stale-sensor watchdog and malformed-input counts
on /diagnostics.

On the real cell (config/graphs/real.yaml):
- ``twin: true``: a PyBullet twin of the UR5 follows /joint_states (+ the gripper width) and its rendered arm
  cloud replaces the real arm's points (vtdp_ros.real.twin); ``colour_drop_rgb_min/max`` threshold a background
  colour away; the workspace crop follows as in simulation;
- ``camera_calibration``: T_base_camera from `vtdp calibrate camera` (instead of the extrinsics topic);
- the pads pair within ``pad_pair_tolerance_ms`` (two USB sensors are never stamped alike), and with
  ``pad_pose_by_stamp`` each cloud takes the pad pose nearest its stamp, else the newest;
- ``sensor_qos: best_effort`` subscribes the sensor streams best-effort, which matches reliable publishers and
  best-effort (SENSOR_DATA) ones such as realsense-ros (default ``reliable``: a best-effort reader of a reliable
  writer gets best-effort delivery, and large clouds lose fragments on a loaded host);
- ``tactile_alignment``: the real pad clouds mapped onto the simulated pads' (vtdp_ros.real.alignment).
"""

from __future__ import annotations

from collections import deque

import numpy as np
from rclpy.node import Node

from msgs_py import geometry, images, pointcloud2
from msgs_py import topics as T
from msgs_py.errors import MessageFormatError
from msgs_py.stamps import require_frame, time_to_ns
from msgs_py.topics import QosSpec
from vtdp_ros.graph.cloud_ops import CropRegion
from vtdp_ros.graph.config import load_safety, resolve_config_path
from vtdp_ros.graph.merger import MergerSettings, TwinMerger
from vtdp_ros.graph.watchdog import StaleWatchdog
from vtdp_ros.nodes.common import (
    declare,
    diagnostics,
    diagnostics_publisher,
    now_ns,
    publisher,
    steady_timer,
    subscription,
)

INPUTS = ("camera", "tactile", "tcp")

TCP_POSE_HISTORY = 64          # TCP poses (and waiting camera frames) kept for pairing frames by stamp
_OLDER_THAN_KNOWN = object()   # _tcp_pose_for: the frame is older than every pose kept


class TwinMergerNode(Node):
    def __init__(self) -> None:
        super().__init__("twin_merger")
        p = declare(
            self,
            {
                "crop_box_min_m": [0.2, -0.35, 0.012],
                "crop_box_max_m": [0.8, 0.35, 0.5],
                "gripper_radius_m": 0.12,
                "n_visual": 256,
                "n_tactile": 128,
                "prefilter_max_points": 4096,
                "voxel_m": 0.0,
                "nan_policy": "drop",
                "safety_config": "config/safety.yaml",
                "diagnostics_period_s": 0.5,
                "camera_pose_base": [0.0],
                "startup_grace_s": 10.0,
                "latest_only": True,
                "pad_pose_by_stamp": True,
                # lockstep: crop a camera frame around the TCP of its own stamp (waits for that pose; a
                # frame between state stamps takes the newest earlier pose), so the merge is deterministic
                "tcp_by_stamp": False,
                "pad_pair_tolerance_ms": 10.0,
                # reliable, or best_effort: matches best-effort writers (realsense-ros with SENSOR_DATA) too, but then
                # a reliable writer's large clouds arrive best-effort as well (fragments lost under load: frames drop)
                "sensor_qos": "reliable",
                "camera_calibration": "",  # YAML from `vtdp calibrate camera`; overrides camera_pose_base
                "twin": False,
                "twin_arm_margin_m": 0.01,
                # fx, fy, cx, cy, width, height of the depth stream; [0.0]: its camera_info (sensors.yaml until then)
                "twin_intrinsics": [0.0],
                "colour_drop_rgb_min": [-1.0],  # [-1.0]: no colour threshold
                "colour_drop_rgb_max": [-1.0],
                "tactile_alignment": "",  # YAML (config/calibration/tactile_alignment.yaml): real pads -> sim pads
            },
        )
        region = CropRegion.from_lists(p["crop_box_min_m"], p["crop_box_max_m"], p["gripper_radius_m"])
        tolerance_ms = float(p["pad_pair_tolerance_ms"])
        if not tolerance_ms >= 0 or tolerance_ms == float("inf"):
            raise ValueError(f"parameter pad_pair_tolerance_ms: expected a finite number >= 0, got {tolerance_ms}")
        if p["sensor_qos"] not in ("reliable", "best_effort"):
            raise ValueError(f"parameter sensor_qos: expected reliable or best_effort, got {p['sensor_qos']!r}")
        self.core = TwinMerger(
            MergerSettings(
                region, int(p["n_visual"]), int(p["n_tactile"]), int(p["prefilter_max_points"]), float(p["voxel_m"])
            ),
            pose_by_stamp=bool(p["pad_pose_by_stamp"]),
            pair_tolerance_ns=int(round(tolerance_ms * 1e6)),
        )
        self.nan_policy = str(p["nan_policy"])
        if len(p["camera_pose_base"]) == 7:  # calibration from config instead of the extrinsics topic
            self.core.set_camera_pose(p["camera_pose_base"][:3], p["camera_pose_base"][3:])
        self.T_base_camera_file = None
        if str(p["camera_calibration"]):
            from scipy.spatial.transform import Rotation

            from vtdp_ros.real.twin import load_camera_calibration

            self.T_base_camera_file = load_camera_calibration(resolve_config_path(str(p["camera_calibration"])))
            self.core.set_camera_pose(self.T_base_camera_file[:3, 3],
                                      Rotation.from_matrix(self.T_base_camera_file[:3, :3]).as_quat())
        self.colour_drop = self._colour_box(p["colour_drop_rgb_min"], p["colour_drop_rgb_max"])
        self.tactile_alignment = None
        if str(p["tactile_alignment"]):
            from vtdp_ros.real.alignment import load_tactile_alignment

            self.tactile_alignment = load_tactile_alignment(resolve_config_path(str(p["tactile_alignment"])))
        self.twin_joints = None
        self.twin_width_m: float | None = None
        if bool(p["twin"]):
            self._start_twin(p)
        stale_s = load_safety(p["safety_config"]).stale_sensor_ms / 1000.0
        self.watchdog = StaleWatchdog({name: stale_s for name in INPUTS}, self._now_s(), float(p["startup_grace_s"]))
        self.rejected: dict[str, int] = {}
        self.rejected_fields: dict[str, int] = {}
        self.last_error = ""
        self.published = {"visual": 0, "tactile": 0}
        self._waiting_cloud = None
        self.tcp_by_stamp = bool(p["tcp_by_stamp"])
        # (stamp, position) of the recent TCP poses, oldest first: a camera frame can arrive after the poses of its
        # own stamp and the next ones (the camera is its own process), and must still find its pose
        self._tcp_poses: deque[tuple[int, object]] = deque(maxlen=TCP_POSE_HISTORY)
        self._frames_for_tcp: list = []  # camera frames waiting for the TCP pose of their stamp
        deep = not p["latest_only"]
        self._visual_pub = publisher(self, T.POLICY_VISUAL, deep=deep)
        self._tactile_pub = publisher(self, T.POLICY_TACTILE, deep=deep)
        self._diag_pub = diagnostics_publisher(self)
        if p["sensor_qos"] == "best_effort" and not p["latest_only"]:
            raise ValueError("parameter sensor_qos: best_effort needs latest_only (lockstep needs every frame)")
        reliability = str(p["sensor_qos"])
        self.sensor_qos = {depth: QosSpec(reliability, "volatile", depth) for depth in (1, 5, 10, 200)}
        stream, latest = (self.sensor_qos[5], self.sensor_qos[1]) if p["latest_only"] else (self.sensor_qos[200],) * 2
        # real-time: work on the newest frame only; lockstep: every frame (deterministic outputs)
        subscription(self, T.CAMERA_POINTS, self._on_camera, qos=latest)
        subscription(self, T.CAMERA_EXTRINSICS, self._guard("camera_extrinsics", self._on_extrinsics))
        subscription(self, T.TCP_POSE, self._guard("tcp", self._on_tcp),
                     qos=self.sensor_qos[10] if p["latest_only"] else None)
        for side in T.PAD_SIDES:
            pads = T.pad_topics(side)
            subscription(
                self,
                pads.points,
                self._guard(f"{side}_points", lambda m, s=side: self._on_pad(s, m)),
                qos=stream,
            )
            subscription(
                self,
                pads.pose,
                self._guard(f"{side}_pose", lambda m, s=side: self._on_pad_pose(s, m)),
                qos=stream,
            )
        if self.core.arm_twin is not None:
            subscription(self, T.JOINT_STATES, self._guard("joint_states", self._on_joint_states),
                         qos=self.sensor_qos[10])
            subscription(self, T.GRIPPER_STATE, self._guard("gripper", self._on_gripper_state),
                         qos=self.sensor_qos[10])
            if self._twin_intrinsics_from_info:
                subscription(self, T.CAMERA_DEPTH_INFO, self._guard("depth_info", self._on_depth_info),
                             qos=self.sensor_qos[1])
        steady_timer(self, float(p["diagnostics_period_s"]), self._on_diagnostics_timer)
        steady_timer(self, 0.05, self._check_watchdog)

    @staticmethod
    def _colour_box(low: list, high: list) -> tuple[list[float], list[float]] | None:
        if list(low) == [-1.0] and list(high) == [-1.0]:
            return None
        from vtdp_ros.real.twin import colour_keep_mask

        colour_keep_mask(np.zeros((0, 3)), low, high)  # validates the box (ValueError naming it)
        return list(low), list(high)

    def _start_twin(self, p: dict) -> None:
        from vtdp_ros.real.twin import ArmTwin, CameraModel

        if self.core.T_base_camera is None:
            raise ValueError("parameter twin: the twin needs the camera pose (camera_calibration or camera_pose_base)")
        k = [float(v) for v in p["twin_intrinsics"]]
        if k != [0.0] and (len(k) != 6 or min(k[0], k[1], k[4], k[5]) <= 0):
            raise ValueError(f"parameter twin_intrinsics: expected fx, fy, cx, cy, width, height (> 0), got {k}")
        camera = None if k == [0.0] else CameraModel(k[0], k[1], k[2], k[3], int(k[4]), int(k[5]))
        twin = ArmTwin(self.core.T_base_camera, camera)
        self._twin_intrinsics_from_info = camera is None
        margin = float(p["twin_arm_margin_m"])
        if not 0 < margin < 0.2:
            raise ValueError(f"parameter twin_arm_margin_m: expected a number in (0, 0.2), got {margin}")
        self.twin_joints = twin.joint_names
        self.core.arm_margin_m = margin
        self._twin = twin
        self._twin_posed = False
        self.core.arm_twin = self  # arm_points_base() below

    def arm_points_base(self) -> np.ndarray:
        """The twin's arm cloud, once the twin follows a joint state (before, there is no arm to replace)."""
        return self._twin.arm_points_base() if self._twin_posed else np.zeros((0, 3), np.float32)

    def _on_depth_info(self, msg) -> None:  # noqa: ANN001
        from vtdp_ros.real.twin import CameraModel

        k = images.intrinsics_from_camera_info(msg)
        camera = CameraModel(k.fx, k.fy, k.cx, k.cy, k.width, k.height)
        if camera != self._twin.camera_model:
            self._twin.set_camera_model(camera)
            self.get_logger().info(f"twin camera from camera_info: {k.width}x{k.height}, fx {k.fx:.1f}")

    def _on_joint_states(self, msg) -> None:  # noqa: ANN001
        state = geometry.msg_to_joint_state(msg, self.twin_joints)  # by name: drivers publish in their own order
        self._twin.set_state(state.position, self.twin_width_m)
        self._twin_posed = True

    def _on_gripper_state(self, msg) -> None:  # noqa: ANN001
        self.twin_width_m = float(geometry.msg_to_joint_state(msg, [T.GRIPPER_JOINT]).position[0])

    def close(self) -> None:
        twin = getattr(self, "_twin", None)
        if twin is not None:
            twin.close()

    def _now_s(self) -> float:
        """Node clock: wall time in real-time mode, sim time under use_sim_time (lockstep), so a
        paused lockstep simulation is not 'stale' while sensor gaps in sim time are."""
        return self.get_clock().now().nanoseconds / 1e9

    def _guard(self, name: str, handler):  # noqa: ANN001, ANN202
        def callback(msg) -> None:  # noqa: ANN001
            try:
                handler(msg)
            except MessageFormatError as error:
                self.rejected[name] = self.rejected.get(name, 0) + 1
                self.rejected_fields[error.field] = self.rejected_fields.get(error.field, 0) + 1
                self.last_error = f"{name}: {error}"
                self.get_logger().warning(f"rejected {name} message: {error}")
                self._publish_diagnostics()

        return callback

    def _on_camera(self, msg) -> None:  # noqa: ANN001
        self._guard("camera_points", self._camera)(msg)

    def _camera(self, msg, tcp_position: object = None) -> None:  # noqa: ANN001
        require_frame(msg.header, T.CAMERA_DEPTH_FRAME)
        keep = None
        if self.colour_drop is not None:
            from vtdp_ros.real.twin import colour_keep_mask

            fields = pointcloud2.msg_to_fields(msg, ("x", "y", "z", "rgb"), nan_policy=self.nan_policy)
            xyz = np.ascontiguousarray(fields[:, :3])
            keep = colour_keep_mask(pointcloud2.unpack_rgb(fields[:, 3]), *self.colour_drop)
        else:
            xyz = pointcloud2.msg_to_xyz(msg, nan_policy=self.nan_policy)  # type: ignore[arg-type]
        self.watchdog.feed("camera", self._now_s())
        stamp = time_to_ns(msg.header.stamp)
        if self.tcp_by_stamp:
            position = tcp_position if tcp_position is not None else self._tcp_pose_for(stamp)
            if position is None or position is _OLDER_THAN_KNOWN:
                # its pose is still to come (or sim time restarted and the new episode's poses are on their way)
                self._frames_for_tcp = [*self._frames_for_tcp[-(TCP_POSE_HISTORY - 1):], msg]
                return
            self.core.set_tcp(position)
        cloud = self.core.visual(xyz, seed=stamp % (2**32), keep=keep)
        if self.tcp_by_stamp:
            self.core.set_tcp(self._tcp_poses[-1][1])  # the crop of later frames starts from the newest pose
        self._waiting_cloud = msg if cloud is None else None  # no extrinsic yet: redo when it arrives
        if cloud is not None:
            self._visual_pub.publish(pointcloud2.xyz_to_msg(cloud, T.BASE_FRAME, stamp))
            self.published["visual"] += 1

    def _on_extrinsics(self, msg) -> None:  # noqa: ANN001
        require_frame(msg.header, T.BASE_FRAME)
        self.core.set_camera_pose(*geometry.msg_to_pose(msg))
        if self._waiting_cloud is not None:
            self._camera(self._waiting_cloud)

    def _on_tcp(self, msg) -> None:  # noqa: ANN001
        require_frame(msg.header, T.BASE_FRAME)
        position = geometry.msg_to_pose(msg)[0]
        self.core.set_tcp(position)
        self.watchdog.feed("tcp", self._now_s())
        if self.tcp_by_stamp:
            stamp = time_to_ns(msg.header.stamp)
            if self._tcp_poses and stamp <= self._tcp_poses[-1][0]:
                self._tcp_poses.clear()  # sim time restarted or repeated (a reset): the old poses are no one's
            self._tcp_poses.append((stamp, position))
            frames, self._frames_for_tcp = self._frames_for_tcp, []
            for frame in frames:
                frame_position = self._tcp_pose_for(time_to_ns(frame.header.stamp))
                if frame_position is None:
                    self._frames_for_tcp.append(frame)  # newer than every pose: still waiting
                elif frame_position is not _OLDER_THAN_KNOWN:  # (older than every kept pose: dropped)
                    self._guard("camera_points", lambda m, at=frame_position: self._camera(m, tcp_position=at))(frame)

    def _tcp_pose_for(self, stamp: int) -> object:
        """The TCP position a camera frame of this stamp is cropped around: the pose of that stamp, else (a frame
        between two state stamps) the newest earlier one; None while the frame is newer than every pose (its pose
        is to come); _OLDER_THAN_KNOWN when it is older than every pose kept."""
        if not self._tcp_poses or stamp > self._tcp_poses[-1][0]:
            return None
        for pose_stamp, position in reversed(self._tcp_poses):  # newest first: a repeated stamp takes its newest
            if pose_stamp <= stamp:
                return position
        return _OLDER_THAN_KNOWN

    def _on_pad_pose(self, side: str, msg) -> None:  # noqa: ANN001
        require_frame(msg.header, T.BASE_FRAME)
        self._publish_tactile(
            self.core.set_pad_pose(side, *geometry.msg_to_pose(msg), time_to_ns(msg.header.stamp)), msg
        )

    def _on_pad(self, side: str, msg) -> None:  # noqa: ANN001
        require_frame(msg.header, T.pad_frame(side))
        points = pointcloud2.msg_to_xyz(msg, nan_policy=self.nan_policy)  # type: ignore[arg-type]
        if self.tactile_alignment is not None:
            points = self.tactile_alignment.apply(side, points)
        self.watchdog.feed("tactile", self._now_s())
        self._publish_tactile(self.core.add_pad_points(side, time_to_ns(msg.header.stamp), points), msg)

    def _publish_tactile(self, cloud, source) -> None:  # noqa: ANN001
        if cloud is not None:
            # the newest pad cloud's stamp (pads paired within the tolerance; equal in simulation)
            stamp = self.core.merged_stamp_ns if self.core.merged_stamp_ns is not None else time_to_ns(
                source.header.stamp)
            self._tactile_pub.publish(pointcloud2.xyz_to_msg(cloud, T.BASE_FRAME, stamp))
            self.published["tactile"] += 1

    def _check_watchdog(self) -> None:
        changed = self.watchdog.check(self._now_s())
        for name, stale in changed:
            if stale:
                self.get_logger().error(f"input '{name}' STALE")
            else:
                self.get_logger().info(f"input '{name}' back")
        if changed:
            self._publish_diagnostics()

    def _on_diagnostics_timer(self) -> None:
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        now = self._now_s()
        statuses = []
        for name in INPUTS:
            age = self.watchdog.age_s(name, now)
            stale = self.watchdog.inputs[name].stale
            statuses.append(
                (
                    f"input {name}",
                    "stale" if stale else "ok",
                    "STALE" if stale else "ok",
                    {"age_s": "never" if age is None else f"{age:.3f}"},
                )
            )
        values = {f"rejected_{k}": v for k, v in self.rejected.items()}
        values.update({f"rejected_field_{k}": v for k, v in self.rejected_fields.items()})
        values.update({f"published_{k}": v for k, v in self.published.items()})
        statuses.append(("inputs", "warn" if self.rejected else "ok", self.last_error or "ok", values))
        self._diag_pub.publish(diagnostics(self, now_ns(self), statuses))


def main(argv: list[str] | None = None) -> int:
    from vtdp_ros.nodes.common import run_main

    return run_main(lambda: [TwinMergerNode()], argv)


if __name__ == "__main__":
    raise SystemExit(main())
