"""gelsight_node: one GelSight Mini through OpenCV -> the simulated pad's topics (same names, types and layout as
sim_tactile_node) plus the raw camera image.

- /gelsight/<side>/image_raw      rgb8, the processing image (border cut, resized as at calibration)
- /gelsight/<side>/depth/image_raw 32FC1 penetration depth (m) on the sim's taxel grid (25 x 20, rows along pad x)
- /gelsight/<side>/points          the taxels in contact, (x, y, -depth) in gelsight_<side>_pad
- /gelsight/<side>/contact_wrench  normal force from the sim's gel law (k_w x integral of depth); the Mini measures
                                   no shear without marker tracking: shear and torque are published as 0

Depth: photometric stereo (vtdp_ros.real.gelsight_depth) with the lookup table of `vtdp gelsight calibrate`. The
first ``reference_frames`` frames (no contact!) are averaged into the reference. The pad pose in base comes from
the kinematics publisher, not from here. ``device``: a camera index ("0") or a path (/dev/v4l/by-id/..., or an
image sequence such as frames/%03d.png, which OpenCV plays like a camera). No camera: one error line, exit 2;
frames lost mid-run: ERROR on /diagnostics, nothing published (downstream stale watchdogs stop motion), reopened
once a second (then a new no-contact reference is taken).
"""

from __future__ import annotations

import time

import numpy as np
from rclpy.node import Node

from msgs_py import geometry, images, pointcloud2
from msgs_py import topics as T
from vtdp_ros.nodes.common import declare, diagnostics, diagnostics_publisher, now_ns, publisher, steady_timer
from vtdp_ros.real.gelsight_depth import GelSightReconstructor, GradientLUT, normal_force_n, preprocess


def open_camera(device: str):  # noqa: ANN201 - cv2.VideoCapture
    """cv2.VideoCapture of an index ("0") or a path; ValueError naming the device when it does not open."""
    import cv2

    text = str(device).strip()
    if not text:
        raise ValueError("parameter device: a camera index or a device path is required")
    source: int | str = int(text) if text.isdigit() else text
    capture = cv2.VideoCapture(source)
    if not capture.isOpened():
        capture.release()
        raise ValueError(f"no GelSight camera at device {text!r} (cv2.VideoCapture could not open it; check the "
                         "USB cable and `v4l2-ctl --list-devices`)")
    return capture


class GelSightNode(Node):
    def __init__(self) -> None:
        super().__init__("gelsight")
        p = declare(self, {"side": "left", "device": "0", "lut": "", "rate_hz": 25.0, "reference_frames": 10,
                           "contact_threshold_m": 5e-5, "publish_image": True, "diagnostics_period_s": 1.0})
        if p["side"] not in T.PAD_SIDES:
            raise ValueError(f"parameter side: expected one of {T.PAD_SIDES}, got {p['side']!r}")
        for key in ("rate_hz", "contact_threshold_m", "diagnostics_period_s"):
            value = float(p[key])
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"parameter {key}: expected a finite number > 0, got {p[key]!r}")
        if int(p["reference_frames"]) < 1:
            raise ValueError(f"parameter reference_frames: expected an integer >= 1, got {p['reference_frames']}")
        if not str(p["lut"]):
            raise ValueError("parameter lut: a lookup table from `vtdp gelsight calibrate` is required")
        from vtdp_ros.graph.config import resolve_config_path

        lut = GradientLUT.load(resolve_config_path(str(p["lut"])))
        from sim_bridge.config import load_cell_config
        from vtdp_ros.real.gelsight_depth import PadGeometry

        gel = load_cell_config().sensors.gelsight_mini
        self.geometry = PadGeometry(tuple(float(v) for v in gel.sensing_area_m), tuple(int(v) for v in gel.taxel_grid))
        self.winkler_n_m3 = float(gel.winkler_stiffness_n_m3)
        self.size_px = (int(lut.meta.get("image_cols", 320)), int(lut.meta.get("image_rows", 240)))
        self.border_fraction = float(lut.meta.get("border_fraction", 0.0))
        self.reconstructor = GelSightReconstructor(lut, self.geometry, float(p["contact_threshold_m"]),
                                                   float(gel.gel_thickness_m))
        self.device = str(p["device"])
        self.capture = open_camera(self.device)
        self.side = str(p["side"])
        self.frame_id = T.pad_frame(self.side)
        self.n_reference = int(p["reference_frames"])
        self._reference_frames: list[np.ndarray] = []
        self.publish_image = bool(p["publish_image"])
        pads = T.pad_topics(self.side)
        self._points = publisher(self, pads.points)
        self._depth = publisher(self, pads.depth)
        self._contact = publisher(self, pads.contact)
        self._image = publisher(self, T.pad_image_topic(self.side))
        self._diag = diagnostics_publisher(self)
        self.frames, self.read_failures, self.error = 0, 0, ""
        self._last_reopen = 0.0
        self.create_timer(1.0 / float(p["rate_hz"]), self._on_timer)
        steady_timer(self, float(p["diagnostics_period_s"]), self._publish_diagnostics)
        self.get_logger().info(f"gelsight {self.side} up: device {self.device}, {self.size_px[0]}x{self.size_px[1]}, "
                               f"reference from the first {self.n_reference} frames")

    def _on_timer(self) -> None:
        if self.capture is None:
            self._reopen()
            return
        ok, frame = self.capture.read()
        if not ok or frame is None:
            self.read_failures += 1
            self.error = f"camera {self.device}: no frame (disconnected?)"
            self.get_logger().error(self.error)
            self.capture.release()
            self.capture = None
            self._publish_diagnostics()
            return
        stamp = now_ns(self)
        try:
            image = preprocess(frame, self.size_px, self.border_fraction)
        except ValueError as error:
            self.error = f"camera {self.device}: {error}"
            self.read_failures += 1
            return
        if self.reconstructor.reference is None:
            self._reference_frames.append(image)
            if len(self._reference_frames) >= self.n_reference:
                self.reconstructor.set_reference(np.stack(self._reference_frames))
                self._reference_frames = []
                self.get_logger().info("no-contact reference set")
            return
        self.error = ""
        result = self.reconstructor.reconstruct(image)
        if self.publish_image:
            self._image.publish(images.image_to_msg(image, "rgb8", self.frame_id, stamp))
        self._depth.publish(images.image_to_msg(result.depth_image_m, "32FC1", self.frame_id, stamp))
        self._points.publish(pointcloud2.xyz_to_msg(result.points_pad, self.frame_id, stamp))
        force_n = normal_force_n(result.depth_image_m, self.geometry, self.winkler_n_m3)
        self._contact.publish(geometry.contact_to_wrench_msg(force_n, np.zeros(2), 0.0, self.frame_id, stamp))
        self.frames += 1

    def _reopen(self) -> None:
        if time.monotonic() - self._last_reopen < 1.0:
            return
        self._last_reopen = time.monotonic()
        try:
            self.capture = open_camera(self.device)
            # a new reference: the sensor may have been touched or moved while it was away
            self.reconstructor.reference = None
            self._reference_frames = []
            self.get_logger().info(f"camera {self.device} reopened; taking a new no-contact reference")
        except ValueError:
            self.capture = None

    def _publish_diagnostics(self) -> None:
        level = "error" if self.error else ("ok" if self.reconstructor.reference is not None else "warn")
        message = self.error or ("ok" if self.reconstructor.reference is not None else "collecting the reference")
        values = {"frames": self.frames, "read_failures": self.read_failures, "device": self.device}
        self._diag.publish(diagnostics(self, now_ns(self), [(f"gelsight {self.side}", level, message, values)]))

    def close(self) -> None:
        if self.capture is not None:
            self.capture.release()
            self.capture = None


def main(argv: list[str] | None = None) -> int:
    from vtdp_ros.nodes.common import run_main

    return run_main(lambda: [GelSightNode()], argv)


if __name__ == "__main__":
    raise SystemExit(main())
