"""realsense_node: a RealSense D415 through pyrealsense2, on realsense-ros's topics and frames.

Publishes what realsense-ros (camera_namespace camera, camera_name camera) publishes and our graph consumes
(msgs_py.topics, the same as sim_depth_camera_node):

- /camera/camera/depth/image_rect_raw: 16UC1 in mm, frame camera_depth_optical_frame, + depth/camera_info;
- /camera/camera/color/image_raw: rgb8, frame camera_color_optical_frame, + color/camera_info;
- /camera/camera/depth/color/points: x, y, z (m) + packed rgb in camera_depth_optical_frame (every valid depth
  pixel, coloured by projecting it into the colour image through the factory depth->colour extrinsics).

Profiles (width, height, fps per stream), the device serial and the cloud's depth cut-off come from the
``realsense`` section of config/real_cell.yaml. Stamps are the host clock at frame arrival (realsense-ros's
default). Without a device: one error line ``no RealSense device found (pyrealsense2 saw 0 devices)`` and exit 2;
frames stopping mid-run: /diagnostics ERROR (the node keeps waiting for the camera).

The pyrealsense2-facing part is :class:`RealsenseSource`; there is no camera on the development machines, so
the tests hand the node a fake source that yields synthetic frames through the same small interface.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from rclpy.node import Node

from msgs_py import images, pointcloud2
from msgs_py import topics as T
from vtdp_ros.nodes.common import declare, diagnostics, diagnostics_publisher, now_ns, publisher, steady_timer
from vtdp_ros.nodes.real_cell_config import DEFAULT_PATH, RealsenseConfig, load_realsense, positive_parameter


class NoDeviceError(OSError):
    """No (matching) RealSense device is connected (run_main prints it as one line, exit 2)."""


@dataclass(frozen=True)
class StreamGeometry:
    """Intrinsics of both streams and the rigid transform from the depth to the colour optical frame."""

    depth: images.Intrinsics
    color: images.Intrinsics
    depth_to_color_rotation: np.ndarray  # (3, 3)
    depth_to_color_translation_m: np.ndarray  # (3,)


class CameraSource(Protocol):
    def start(self) -> StreamGeometry: ...
    def read(self, timeout_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(depth_mm (H, W) uint16, rgb (H, W, 3) uint8), or None when no frame came within timeout_s."""
    def stop(self) -> None: ...


class RealsenseSource:
    """pyrealsense2 pipeline with the configured depth (z16) and colour (rgb8) profiles."""

    def __init__(self, cfg: RealsenseConfig) -> None:
        try:
            import pyrealsense2 as rs
        except ImportError as error:
            raise NoDeviceError(f"pyrealsense2 is not installed ({error}); pip install -r requirements.txt") from None
        self.rs, self.cfg = rs, cfg
        devices = list(rs.context().query_devices())
        serials = [d.get_info(rs.camera_info.serial_number) for d in devices]
        if not devices:
            raise NoDeviceError("no RealSense device found (pyrealsense2 saw 0 devices); check the USB 3 cable")
        if cfg.serial and cfg.serial not in serials:
            raise NoDeviceError(f"no RealSense device with serial {cfg.serial} (pyrealsense2 saw {len(devices)} "
                                f"devices: {', '.join(serials)}); fix realsense.serial in config/real_cell.yaml")
        self.pipeline = rs.pipeline()
        self.depth_scale_mm = 1.0

    def start(self) -> StreamGeometry:
        rs, cfg = self.rs, self.cfg
        config = rs.config()
        if cfg.serial:
            config.enable_device(cfg.serial)
        config.enable_stream(rs.stream.depth, cfg.depth.width, cfg.depth.height, rs.format.z16, cfg.depth.fps)
        config.enable_stream(rs.stream.color, cfg.color.width, cfg.color.height, rs.format.rgb8, cfg.color.fps)
        try:
            profile = self.pipeline.start(config)
        except RuntimeError as error:
            raise NoDeviceError(f"the RealSense refused the profile depth {cfg.depth} / color {cfg.color}: {error}; "
                                "choose a supported width/height/fps in config/real_cell.yaml") from None
        # z16 units -> mm (a D415 reports 0.001 m per unit, i.e. mm already)
        self.depth_scale_mm = float(profile.get_device().first_depth_sensor().get_depth_scale()) * 1000.0
        depth_profile = profile.get_stream(rs.stream.depth).as_video_stream_profile()
        color_profile = profile.get_stream(rs.stream.color).as_video_stream_profile()
        extrinsics = depth_profile.get_extrinsics_to(color_profile)

        def intrinsics(p) -> images.Intrinsics:  # noqa: ANN001
            k = p.get_intrinsics()
            return images.Intrinsics(k.fx, k.fy, k.ppx, k.ppy, k.width, k.height)

        return StreamGeometry(intrinsics(depth_profile), intrinsics(color_profile),
                              np.asarray(extrinsics.rotation, float).reshape(3, 3).T,  # librealsense: column-major
                              np.asarray(extrinsics.translation, float))

    def read(self, timeout_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        ok, frames = self.pipeline.try_wait_for_frames(int(timeout_s * 1000))
        if not ok:
            return None
        depth, color = frames.get_depth_frame(), frames.get_color_frame()
        if not depth or not color:
            return None
        raw = np.asanyarray(depth.get_data())
        depth_mm = raw if self.depth_scale_mm == 1.0 else np.round(raw * self.depth_scale_mm).astype(np.uint16)
        return np.array(depth_mm, dtype=np.uint16), np.array(np.asanyarray(color.get_data()), dtype=np.uint8)

    def stop(self) -> None:
        try:
            self.pipeline.stop()
        except RuntimeError:
            pass  # never started


def depth_to_points(depth_mm: np.ndarray, k: images.Intrinsics, max_depth_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(points (N, 3) m in the depth optical frame, flat pixel indices (N,)) of valid pixels (0 < z <= max)."""
    z = depth_mm.reshape(-1).astype(np.float64) / 1000.0
    index = np.flatnonzero((z > 0) & (z <= max_depth_m))
    v, u = np.divmod(index, depth_mm.shape[1])
    z = z[index]
    return np.column_stack([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z]), index


def colorize(points_depth: np.ndarray, rgb: np.ndarray, geometry: StreamGeometry) -> np.ndarray:
    """(N, 3) uint8 colour of each depth point: projected into the colour image (black where it falls outside)."""
    in_color = points_depth @ geometry.depth_to_color_rotation.T + geometry.depth_to_color_translation_m
    k = geometry.color
    z = np.where(in_color[:, 2] > 1e-6, in_color[:, 2], np.nan)
    with np.errstate(invalid="ignore"):
        u = np.round(in_color[:, 0] / z * k.fx + k.cx)
        v = np.round(in_color[:, 1] / z * k.fy + k.cy)
    inside = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < rgb.shape[1]) & (v >= 0) & (v < rgb.shape[0])
    out = np.zeros((len(points_depth), 3), np.uint8)
    out[inside] = rgb[v[inside].astype(int), u[inside].astype(int)]
    return out


class RealsenseNode(Node):
    def __init__(self, source_factory=None, config: str = DEFAULT_PATH, context=None) -> None:  # noqa: ANN001
        """``source_factory``: Callable[[RealsenseConfig], CameraSource] (default: the pyrealsense2 one);
        ``config``: the default of the ``config`` parameter; ``context``: an rclpy context (default: global)."""
        super().__init__("realsense", context=context)
        p = declare(self, {"config": config, "diagnostics_period_s": 1.0})
        self.cfg = load_realsense(p["config"])
        self.source: CameraSource = (source_factory or RealsenseSource)(self.cfg)
        self.geometry = self.source.start()
        for name, k, want in (("depth", self.geometry.depth, self.cfg.depth),
                              ("color", self.geometry.color, self.cfg.color)):
            if (k.width, k.height) != (want.width, want.height):
                self.source.stop()
                raise NoDeviceError(f"the camera's {name} stream is {k.width}x{k.height}, config asks "
                                    f"{want.width}x{want.height}")
        specs = (T.CAMERA_DEPTH, T.CAMERA_DEPTH_INFO, T.CAMERA_COLOR, T.CAMERA_COLOR_INFO, T.CAMERA_POINTS)
        self._pubs = {s.name: publisher(self, s) for s in specs}
        self._diag_pub = diagnostics_publisher(self)
        self.frames = 0
        self.reason = "streaming"
        self._last_frame_s = time.monotonic()
        self._stop = threading.Event()
        diagnostics_period_s = positive_parameter("diagnostics_period_s", p["diagnostics_period_s"])
        steady_timer(self, diagnostics_period_s, self._publish_diagnostics)
        self._thread = threading.Thread(target=self._loop, name="realsense-frames", daemon=True)
        self._thread.start()
        self.get_logger().info(f"realsense up: depth {self.cfg.depth}, color {self.cfg.color}")

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self.source.read(self.cfg.frame_timeout_s)
            except RuntimeError as error:  # the device was unplugged
                frame, self.reason = None, f"camera error: {error}"
            if frame is None:
                if time.monotonic() - self._last_frame_s > self.cfg.frame_timeout_s and self.reason == "streaming":
                    self.reason = f"no frames for {self.cfg.frame_timeout_s:g} s (cable? USB bandwidth?)"
                    self.get_logger().error(self.reason)
                    self._publish_diagnostics()
                continue
            self._last_frame_s = time.monotonic()
            self.reason = "streaming"
            self.publish_frame(*frame)

    def publish_frame(self, depth_mm: np.ndarray, rgb: np.ndarray) -> None:
        stamp = now_ns(self)
        g = self.geometry
        self._pubs[T.CAMERA_DEPTH.name].publish(images.image_to_msg(depth_mm, "16UC1", T.CAMERA_DEPTH_FRAME, stamp))
        self._pubs[T.CAMERA_COLOR.name].publish(images.image_to_msg(rgb, "rgb8", T.CAMERA_COLOR_FRAME, stamp))
        self._pubs[T.CAMERA_DEPTH_INFO.name].publish(images.camera_info_from_intrinsics(g.depth, T.CAMERA_DEPTH_FRAME,
                                                                                        stamp))
        self._pubs[T.CAMERA_COLOR_INFO.name].publish(images.camera_info_from_intrinsics(g.color, T.CAMERA_COLOR_FRAME,
                                                                                        stamp))
        if self.cfg.publish_points:
            points, _ = depth_to_points(depth_mm, g.depth, self.cfg.max_depth_m)
            colors = colorize(points, rgb, g)
            self._pubs[T.CAMERA_POINTS.name].publish(pointcloud2.xyz_fields_to_msg(
                points.astype(np.float32), {"rgb": pointcloud2.pack_rgb(colors)}, T.CAMERA_DEPTH_FRAME, stamp))
        self.frames += 1

    def _publish_diagnostics(self) -> None:
        level = "ok" if self.reason == "streaming" else "error"
        self._diag_pub.publish(diagnostics(self, now_ns(self), [("camera", level, self.reason,
                                                                  {"frames": self.frames})]))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=self.cfg.frame_timeout_s + 1.0)
        self.source.stop()


def main(argv: list[str] | None = None) -> int:
    from vtdp_ros.nodes.common import run_main

    return run_main(lambda: [RealsenseNode()], argv)


if __name__ == "__main__":
    raise SystemExit(main())
