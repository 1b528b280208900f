"""realsense_node: realsense-ros topics, encodings and frames from a FAKE camera source (no D415 here; the node
runs in this process with the fake, the probe in its own context over DDS); the cloud's geometry and colours;
no device -> the documented error line and exit 2 (the real pyrealsense2, which sees no camera here)."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from graph.harness import REPO, Probe
from rclpy.executors import SingleThreadedExecutor

from msgs_py import images, pointcloud2
from msgs_py import topics as T
from vtdp_ros.nodes.realsense_node import RealsenseNode, StreamGeometry, colorize, depth_to_points

W, H = 160, 120
K = images.Intrinsics(fx=140.0, fy=140.0, cx=79.5, cy=59.5, width=W, height=H)
BASELINE_M = 0.015  # D415-like depth -> colour offset along x
PLANE_MM = 1000


class FakeSource:
    """Synthetic frames: a plane 1 m away with a 20 mm box in the centre; colour R = column index, G = 200."""

    def __init__(self, cfg) -> None:  # noqa: ANN001
        self.cfg = cfg
        self.running = True
        self.stopped = False

    def start(self) -> StreamGeometry:
        return StreamGeometry(K, K, np.eye(3), np.array([BASELINE_M, 0.0, 0.0]))

    def read(self, timeout_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        if not self.running:
            time.sleep(min(timeout_s, 0.2))
            return None
        time.sleep(1 / 30)
        depth = np.full((H, W), PLANE_MM, np.uint16)
        depth[50:70, 70:90] = PLANE_MM - 20
        depth[0, 0] = 0  # no return: not in the cloud
        rgb = np.zeros((H, W, 3), np.uint8)
        rgb[:, :, 0] = np.arange(W, dtype=np.uint8)[None, :]
        rgb[:, :, 1] = 200
        return depth, rgb

    def stop(self) -> None:
        self.stopped = True


@pytest.fixture(scope="module")
def camera(ros_domain: int, tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Probe, FakeSource, object]]:
    config = tmp_path_factory.mktemp("rs") / "real_cell.yaml"
    text = (REPO / "config/real_cell.yaml").read_text()
    text = text.replace("depth: {width: 640, height: 480, fps: 30}", f"depth: {{width: {W}, height: {H}, fps: 30}}")
    text = text.replace("color: {width: 640, height: 480, fps: 30}", f"color: {{width: {W}, height: {H}, fps: 30}}")
    text = text.replace("frame_timeout_s: 5.0", "frame_timeout_s: 0.5")
    config.write_text(text)
    context = rclpy.Context()  # the node's own context: the probe is a separate DDS participant
    rclpy.init(context=context)
    probe = Probe("rs_probe")
    for spec in (T.CAMERA_DEPTH, T.CAMERA_COLOR, T.CAMERA_DEPTH_INFO, T.CAMERA_COLOR_INFO, T.CAMERA_POINTS,
                 T.DIAGNOSTICS):
        probe.listen(spec)
    sources: list[FakeSource] = []

    def factory(cfg) -> FakeSource:  # noqa: ANN001
        sources.append(FakeSource(cfg))
        return sources[-1]

    node = RealsenseNode(factory, config=str(config), context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield probe, sources[0], node
    finally:
        node.close()
        executor.shutdown()
        thread.join(timeout=5)
        node.destroy_node()
        probe.close()
        rclpy.try_shutdown(context=context)


def test_depth_to_points_and_colour_projection() -> None:
    depth = np.zeros((H, W), np.uint16)
    depth[59, 79] = 1000  # the pixel next to the principal point
    depth[10, 150] = 3000  # beyond the cut-off
    points, index = depth_to_points(depth, K, max_depth_m=2.0)
    assert points.shape == (1, 3) and index.tolist() == [59 * W + 79]
    np.testing.assert_allclose(points[0], [(79 - K.cx) / K.fx, (59 - K.cy) / K.fy, 1.0])
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:, :, 0] = np.arange(W, dtype=np.uint8)[None, :]
    geometry = StreamGeometry(K, K, np.eye(3), np.array([BASELINE_M, 0.0, 0.0]))
    colour = colorize(points, rgb, geometry)
    assert colour[0, 0] == round(79 + BASELINE_M * K.fx)  # 15 mm at 1 m: 2.1 px to the right
    far_left = colorize(np.array([[-10.0, 0.0, 1.0]]), rgb, geometry)
    assert not far_left.any()  # outside the colour image: black


def test_publishes_realsense_ros_topics_encodings_and_frames(camera) -> None:  # noqa: ANN001
    probe, _, _ = camera
    names = [T.CAMERA_DEPTH.name, T.CAMERA_COLOR.name, T.CAMERA_DEPTH_INFO.name, T.CAMERA_COLOR_INFO.name,
             T.CAMERA_POINTS.name]
    assert probe.spin_until(lambda: all(len(probe.messages[n]) >= 2 for n in names), 15)
    depth_msg, color_msg = probe.messages[T.CAMERA_DEPTH.name][-1], probe.messages[T.CAMERA_COLOR.name][-1]
    assert (depth_msg.encoding, depth_msg.header.frame_id) == ("16UC1", T.CAMERA_DEPTH_FRAME)
    assert (color_msg.encoding, color_msg.header.frame_id) == ("rgb8", T.CAMERA_COLOR_FRAME)
    depth = images.msg_to_image(depth_msg, "16UC1")
    assert depth.shape == (H, W) and depth[0, 1] == PLANE_MM and depth[60, 80] == PLANE_MM - 20
    info = probe.messages[T.CAMERA_DEPTH_INFO.name][-1]
    assert info.header.frame_id == T.CAMERA_DEPTH_FRAME and images.intrinsics_from_camera_info(info) == K
    assert probe.messages[T.CAMERA_COLOR_INFO.name][-1].header.frame_id == T.CAMERA_COLOR_FRAME
    cloud = probe.messages[T.CAMERA_POINTS.name][-1]
    assert cloud.header.frame_id == T.CAMERA_DEPTH_FRAME
    assert [f.name for f in cloud.fields] == ["x", "y", "z", "rgb"]
    fields = pointcloud2.msg_to_structured(cloud)
    assert len(fields) == H * W - 1  # every pixel with a return
    z = np.asarray(fields["z"])
    assert np.isclose(z, 1.0).sum() == H * W - 1 - 400 and np.isclose(z, 0.98).sum() == 400
    rgb = pointcloud2.unpack_rgb(np.asarray(fields["rgb"]))
    assert (rgb[:, 1] == 200).mean() > 0.95  # coloured from the colour image (a few project past its edge)


def test_frames_stopping_is_an_error_on_diagnostics(camera) -> None:  # noqa: ANN001
    probe, source, node = camera
    source.running = False
    try:
        assert probe.spin_until(lambda: any(s.level == DiagnosticStatus.ERROR and "no frames" in s.message
                                            for d in probe.messages[T.DIAGNOSTICS.name] for s in d.status), 10)
    finally:
        source.running = True
    assert probe.spin_until(lambda: node.reason == "streaming", 5)


def test_no_device_is_the_documented_error_and_exit_2(tmp_path: Path, ros_domain: int) -> None:
    proc = subprocess.run([sys.executable, "-m", "vtdp_ros.nodes.realsense_node"], capture_output=True, text=True,
                          timeout=60, cwd=REPO)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = [line for line in (proc.stdout + proc.stderr).splitlines()
             if line.strip() and not line.startswith("pybullet build")]
    assert len(lines) == 1 and "no RealSense device found (pyrealsense2 saw 0 devices)" in lines[0], lines
