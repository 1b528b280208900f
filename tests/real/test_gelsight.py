"""GelSight Mini depth (vtdp_ros.real.gelsight_depth), `vtdp gelsight calibrate` and gelsight_node.

The sensor is replaced by a synthetic one defined here, independent of the code under test: a Lambertian gel
lit by three coloured LEDs 120 degrees apart (the Mini's layout), 8-bit images with noise. Sphere presses are
rendered from their analytic depth; the lookup table is calibrated on some presses and another press is
reconstructed. The node reads the images through cv2.VideoCapture (an image sequence plays like a camera).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus

from msgs_py import images, pointcloud2
from msgs_py import topics as T
from vtdp_ros.real.gelsight_depth import (
    CalibrationError,
    GelSightReconstructor,
    GradientLUT,
    PadGeometry,
    calibrate,
    poisson_integrate,
    sphere_press,
)

REPO = Path(__file__).resolve().parents[2]
GEOMETRY = PadGeometry()
SHAPE = (240, 320)  # rows (pad y), cols (pad x)
PX, PY = GEOMETRY.pixel_size_m(SHAPE)
BALL_M = 0.004


def render(gx: np.ndarray, gy: np.ndarray, rng: np.random.Generator, noise: float = 1.0) -> np.ndarray:
    """RGB uint8 of a gel whose depth has gradient (gx, gy): surface z = -depth, normal (gx, gy, 1)."""
    normal = np.stack([gx, gy, np.ones_like(gx)], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    elevation = np.radians(40.0)
    channels = []
    for azimuth in np.radians([0.0, 120.0, 240.0]):
        light = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
        channels.append(255.0 * (0.25 + 0.55 * np.clip(normal @ light, 0.0, None)))
    image = np.stack(channels, axis=-1) + rng.normal(0.0, noise, (*gx.shape, 3))
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def press(centre_px: tuple[float, float], contact_radius_m: float, rng: np.random.Generator):  # noqa: ANN201
    depth, gx, gy = sphere_press(SHAPE, centre_px, contact_radius_m, BALL_M, PX, PY)
    return depth, render(gx, gy, rng)


def flat(rng: np.random.Generator) -> np.ndarray:
    return render(np.zeros(SHAPE), np.zeros(SHAPE), rng)


def calibration_set(rng: np.random.Generator, n: int = 6) -> tuple[list[np.ndarray], np.ndarray]:
    frames = [press((rng.uniform(110, 210), rng.uniform(85, 155)), rng.uniform(0.0016, 0.0030), rng)[1]
              for _ in range(n)]
    return frames, flat(rng)


def errors(true_m: np.ndarray, measured_m: np.ndarray) -> tuple[float, float]:
    """Relative peak-depth error and RMS error over the contact relative to the true RMS depth there."""
    contact = true_m > 0
    peak = abs(float(measured_m.max()) - float(true_m.max())) / float(true_m.max())
    rms = float(np.sqrt(np.mean((measured_m - true_m)[contact] ** 2)) / np.sqrt(np.mean(true_m[contact] ** 2)))
    return peak, rms


@pytest.fixture(scope="module")
def lut_and_reference() -> tuple[GradientLUT, np.ndarray]:
    rng = np.random.default_rng(0)
    frames, reference = calibration_set(rng)
    lut, fits = calibrate(frames, reference, BALL_M, GEOMETRY)
    assert len(fits) == len(frames)
    return lut, reference


def test_poisson_integration_recovers_a_known_surface() -> None:
    x = (np.arange(SHAPE[1]) - 150.0) * PX
    y = (np.arange(SHAPE[0]) - 110.0) * PY
    xx, yy = np.meshgrid(x, y)
    sigma = 0.0015
    depth = 0.001 * np.exp(-(xx**2 + yy**2) / (2 * sigma**2))
    gx, gy = -xx / sigma**2 * depth, -yy / sigma**2 * depth
    recovered = poisson_integrate(gx, gy, PX, PY)
    assert np.abs(recovered - depth).max() < 0.01 * depth.max()
    with pytest.raises(ValueError, match="gradients"):
        poisson_integrate(gx, gy[:-1], PX, PY)


@pytest.mark.parametrize(("centre_px", "contact_radius_m"), [((170.0, 115.0), 0.0024), ((140.0, 100.0), 0.0019)])
def test_sphere_press_depth_within_10_percent(lut_and_reference, centre_px, contact_radius_m) -> None:  # noqa: ANN001
    """Calibrated on 6 presses, a new press's depth: peak and RMS over the contact within 10%."""
    lut, reference = lut_and_reference
    rng = np.random.default_rng(7)
    true_m, image = press(centre_px, contact_radius_m, rng)
    reconstructor = GelSightReconstructor(lut, GEOMETRY)
    reconstructor.set_reference(reference)
    frame = reconstructor.reconstruct(image)
    peak, rms = errors(true_m, frame.depth_m)
    print(f"peak depth {true_m.max() * 1e3:.3f} mm: error {peak:.1%}, RMS over the contact {rms:.1%}")
    assert peak < 0.10 and rms < 0.10
    assert np.abs(frame.depth_m[true_m == 0]).max() < 0.1 * true_m.max()  # the flat gel stays flat
    # the sim's cloud layout: taxel grid (rows along pad x), z = -depth, only taxels in contact, inside the pad
    assert frame.depth_image_m.shape == GEOMETRY.taxel_grid and frame.depth_image_m.dtype == np.float32
    assert len(frame.points_pad) == int((frame.depth_image_m > 0).sum()) > 0
    assert (frame.points_pad[:, 2] < 0).all()
    assert (np.abs(frame.points_pad[:, :2]) <= np.array(GEOMETRY.sensing_area_m) / 2).all()
    deepest = frame.points_pad[np.argmin(frame.points_pad[:, 2])]
    centre_m = np.array([centre_px[0] * PX, centre_px[1] * PY]) - np.array(GEOMETRY.sensing_area_m) / 2
    assert np.linalg.norm(deepest[:2] - centre_m) < 0.0015  # deepest taxel where the ball pressed


def test_calibration_refuses_unusable_frames() -> None:
    rng = np.random.default_rng(1)
    reference = flat(rng)
    with pytest.raises(CalibrationError, match="blank.png: no contact found"):
        calibrate([flat(rng)], reference, BALL_M, GEOMETRY, names=["blank.png"])
    _, image = press((160.0, 120.0), 0.0025, rng)
    with pytest.raises(CalibrationError, match="not below the ball radius"):
        calibrate([image], reference, 0.002, GEOMETRY)


def _write_rgb(path: Path, rgb: np.ndarray) -> None:
    assert cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def _vtdp(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vtdp_ros.cli", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=60)


def test_calibrate_command(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    frames, reference = calibration_set(rng)
    folder = tmp_path / "presses"
    folder.mkdir()
    _write_rgb(folder / "reference.png", reference)
    for k, frame in enumerate(frames):
        _write_rgb(folder / f"press_{k}.png", frame)
    out = tmp_path / "lut.npz"
    done = _vtdp("gelsight", "calibrate", "--frames", str(folder), "--ball-radius-mm", "4", "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert "wrote" in done.stdout and out.is_file()
    lut = GradientLUT.load(out)
    assert lut.meta["n_frames"] == 6 and lut.meta["image_cols"] == 320
    # bad input: one line, exit 2, naming the problem
    _write_rgb(folder / "press_9.png", flat(rng))
    done = _vtdp("gelsight", "calibrate", "--frames", str(folder), "--ball-radius-mm", "4", "--out", str(out))
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "press_9.png: no contact found" in done.stderr
    done = _vtdp("gelsight", "calibrate", "--frames", str(tmp_path / "nope"), "--ball-radius-mm", "4")
    assert done.returncode == 2 and "no such directory" in done.stderr
    with pytest.raises(ValueError, match="not a GelSight lookup table"):
        GradientLUT.load(folder / "reference.png")


def _node(device: str, lut: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "vtdp_ros.nodes.gelsight_node", "--ros-args", "-p", f"device:={device}",
            "-p", f"lut:={lut}", "-p", "side:=left", *extra]


def test_no_camera_is_one_error_line(tmp_path: Path, lut_and_reference) -> None:  # noqa: ANN001
    lut_path = lut_and_reference[0].save(tmp_path / "lut.npz")
    done = subprocess.run(_node("/dev/no-such-gelsight", lut_path), cwd=REPO, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2
    lines = [line for line in done.stderr.splitlines() if "error" in line.lower()]
    assert lines == [lines[0]] and "no GelSight camera at device '/dev/no-such-gelsight'" in lines[0]


def test_node_publishes_the_sim_topics(tmp_path: Path, lut_and_reference, ros_processes) -> None:  # noqa: ANN001
    from graph.harness import Probe

    lut, _ = lut_and_reference
    lut_path = lut.save(tmp_path / "lut.npz")
    rng = np.random.default_rng(3)
    sequence = tmp_path / "camera"
    sequence.mkdir()
    true_m, image = press((165.0, 118.0), 0.0023, rng)
    for k in range(100):  # 5 no-contact frames for the reference, then the press, at 25 Hz: 4 s of camera
        _write_rgb(sequence / f"frame_{k:04d}.png", flat(rng) if k < 5 else image)
    probe = Probe("gelsight_probe")
    try:
        pads = T.pad_topics("left")
        for spec in (pads.points, pads.depth, pads.contact, T.pad_image_topic("left"), T.DIAGNOSTICS):
            probe.listen(spec)
        ros_processes.start(_node(str(sequence / "frame_%04d.png"), lut_path, "-p", "reference_frames:=5"))
        assert probe.spin_until(lambda: len(probe.messages[pads.points.name]) >= 3, 30.0), "no tactile cloud"
        depth_msg = probe.messages[pads.depth.name][-1]
        assert depth_msg.header.frame_id == T.pad_frame("left") and depth_msg.encoding == "32FC1"
        depth = images.msg_to_image(depth_msg)
        assert depth.shape == GEOMETRY.taxel_grid
        peak_error = abs(float(depth.max()) - float(true_m.max())) / float(true_m.max())
        # the taxel image averages over 12.9 x 12 px cells: its peak sits below the point peak
        assert peak_error < 0.25, f"taxel peak {depth.max() * 1e3:.3f} mm vs {true_m.max() * 1e3:.3f} mm"
        cloud = pointcloud2.msg_to_xyz(probe.messages[pads.points.name][-1])
        assert probe.messages[pads.points.name][-1].header.frame_id == T.pad_frame("left")
        assert len(cloud) == int((depth > 0).sum()) > 0
        wrench = probe.messages[pads.contact.name][-1].wrench
        assert wrench.force.z > 0 and wrench.force.x == 0.0
        image_msg = probe.messages[T.pad_image_topic("left").name][-1]
        assert image_msg.encoding == "rgb8" and (image_msg.height, image_msg.width) == SHAPE

        def camera_lost() -> bool:  # the sequence ends as an unplugged camera does: read() fails
            return any(status.level == DiagnosticStatus.ERROR and "no frame" in status.message
                       for array in probe.messages[T.DIAGNOSTICS.name] for status in array.status)

        assert probe.spin_until(camera_lost, 15.0), "no ERROR on /diagnostics after the camera stopped"
        # the node reopens the camera once a second (an image sequence then plays again from its start) and
        # takes a new no-contact reference before it publishes again
        count = len(probe.messages[pads.points.name])
        assert probe.spin_until(lambda: len(probe.messages[pads.points.name]) > count, 10.0), "never reopened"
    finally:
        probe.close()
    time.sleep(0.1)
