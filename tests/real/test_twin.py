"""The digital twin in twin_merger_node (vtdp_ros.real.twin, vtdp_ros.graph.merger): the twin arm lines up with
the simulated arm, camera calibration by a rigid fit, pads 3 ms apart merge, best-effort sensor publishers are
received, and the twin's arm replaces the real one in the scene cloud.

The "real" cell is the simulation: its D415 model renders the scene (the arm's pixels are known from the
segmentation), its joint states are sent as the UR driver sends them (alphabetical joint order).
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from msgs_py import geometry, pointcloud2
from msgs_py import topics as T
from vtdp_ros.graph.cloud_ops import CropRegion
from vtdp_ros.graph.merger import MergerSettings, TwinMerger
from vtdp_ros.real.twin import (
    ArmTwin,
    kabsch,
    load_camera_calibration,
    read_point_pairs,
    replace_arm_points,
    write_camera_calibration,
)

REPO = Path(__file__).resolve().parents[2]
JOINT_OFFSET_RAD = np.array([0.3, -0.15, 0.2, 0.1, -0.2, 0.4])  # away from home, the gripper still in view


@dataclasses.dataclass
class SimScene:
    joints: np.ndarray
    joint_names: list[str]
    width_m: float
    T_base_camera: np.ndarray
    points_camera: np.ndarray   # the D415's cloud
    rgb: np.ndarray
    is_arm: np.ndarray          # per point: a robot pixel
    tcp_m: np.ndarray
    noisy: bool


def _scene(noise: bool) -> SimScene:
    from sim_bridge.config import load_cell_config
    from sim_bridge.world import SimWorld

    config = load_cell_config()
    config.sensors.d415 = dataclasses.replace(config.sensors.d415,
                                              noise={**config.sensors.d415.noise, "enabled": noise})
    with SimWorld(config, seed=0) as world:
        world.reset("OS", 0)
        q = np.asarray(config.robot.ur5.home_joint_positions_rad) + JOINT_OFFSET_RAD
        world.robot.reset(q, 0.06)
        frame = world.capture_camera()
        valid = frame.depth_mm.ravel() > 0
        owners = np.asarray(world.camera.geometry_owner)
        segment = frame.segmentation.ravel()[valid]
        is_arm = (segment >= 0) & (owners[np.clip(segment, 0, None), 0] == world.robot.body_id)
        return SimScene(world.robot.joint_positions(), list(world.robot.joint_names), world.robot.gripper_width_m(),
                        frame.T_base_camera.copy(), frame.points_camera.copy(), frame.rgb.reshape(-1, 3)[valid],
                        is_arm, world.robot.tcp_pose()[0], noise)


@pytest.fixture(scope="module")
def scene() -> SimScene:
    return _scene(noise=True)


def _to_base(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ T[:3, :3].T + T[:3, 3]


def _calibration_file(tmp_path: Path, T_base_camera: np.ndarray, noise_m: float = 0.001) -> Path:
    """`vtdp calibrate camera` on 12 TCP marker positions seen by the camera with ``noise_m`` of noise (the
    command's functions in-process; the command itself in test_kabsch_and_calibration_file)."""
    rng = np.random.default_rng(5)
    base = rng.uniform([0.3, -0.25, 0.05], [0.7, 0.25, 0.4], (12, 3))
    camera = _to_base(np.linalg.inv(T_base_camera), base) + rng.normal(0, noise_m, base.shape)
    pairs = tmp_path / "pairs.yaml"
    pairs.write_text(yaml.safe_dump({"pairs": [{"camera_m": c.tolist(), "base_m": b.tolist()}
                                               for c, b in zip(camera, base, strict=True)]}))
    camera_m, base_m = read_point_pairs(pairs)
    transform, rms_m = kabsch(camera_m, base_m)
    assert rms_m < 2 * noise_m
    return write_camera_calibration(tmp_path / "camera.yaml", transform, rms_m, len(camera_m))


def test_twin_arm_lines_up_with_the_simulated_arm(tmp_path: Path) -> None:
    """Joint states in the UR driver's order (by name) and the camera pose from a calibration fitted on 1 mm-noisy
    marker points: the twin's arm cloud is within 5 mm of the simulated camera's arm points (noise-free D415, so
    the number measures the twin chain, not the stereo noise; with noise see the median check)."""
    clean = _scene(noise=False)
    T_file = load_camera_calibration(_calibration_file(tmp_path, clean.T_base_camera))
    order = sorted(range(6), key=lambda k: clean.joint_names[k])  # alphabetical, as the UR driver publishes
    msg = geometry.joint_state_to_msg([clean.joint_names[k] for k in order], clean.joints[order], [0.0] * 6)
    twin = ArmTwin(T_file)
    try:
        state = geometry.msg_to_joint_state(msg, twin.joint_names)
        twin.set_state(state.position, clean.width_m)
        twin_arm = twin.arm_points_base()
    finally:
        twin.close()
    real_arm = _to_base(clean.T_base_camera, clean.points_camera[clean.is_arm])
    assert len(real_arm) > 500 and len(twin_arm) > 500
    real_to_twin, _ = cKDTree(twin_arm).query(real_arm)
    twin_to_real, _ = cKDTree(real_arm).query(twin_arm)
    print(f"real->twin p95 {np.percentile(real_to_twin, 95) * 1e3:.2f} mm, "
          f"twin->real p95 {np.percentile(twin_to_real, 95) * 1e3:.2f} mm")
    assert np.percentile(real_to_twin, 95) < 0.005 and np.percentile(twin_to_real, 95) < 0.005
    # a twin that ignores the joint names (takes the message order) does not line up
    wrong = ArmTwin(T_file)
    try:
        wrong.set_state(np.asarray(msg.position), clean.width_m)
        off, _ = cKDTree(wrong.arm_points_base()).query(real_arm)
    finally:
        wrong.close()
    assert np.percentile(off, 95) > 0.02


def test_twin_replaces_the_real_arm(scene: SimScene) -> None:
    """With the D415's noise: most arm points are within 5 mm of the twin; after the replacement no real arm point
    survives within the margin and the rest of the scene is kept."""
    twin = ArmTwin(scene.T_base_camera)
    try:
        twin.set_state(scene.joints, scene.width_m)
        arm = twin.arm_points_base()
    finally:
        twin.close()
    base = _to_base(scene.T_base_camera, scene.points_camera).astype(np.float32)
    distance, _ = cKDTree(arm).query(base[scene.is_arm])
    assert np.median(distance) < 0.005
    merged = replace_arm_points(base, arm, margin_m=0.015)
    kept_real = merged[: len(merged) - len(arm)]
    assert np.array_equal(merged[len(merged) - len(arm):], arm)
    assert cKDTree(arm).query(kept_real)[0].min() > 0.015
    survived = cKDTree(kept_real).query(base[scene.is_arm])[0] < 1e-6
    assert survived.mean() < 0.05  # the real arm is (nearly) gone
    assert len(kept_real) > 0.9 * int((~scene.is_arm).sum())  # the scene is not


def test_twin_renders_with_the_real_streams_intrinsics(scene: SimScene) -> None:
    """A 640 x 480 depth profile (config/real_cell.yaml) instead of the sim's 424 x 240: the twin re-renders with
    it (twin_merger takes it from camera_info) and its arm still lines up, with ~4x the points (fx doubles)."""
    from vtdp_ros.real.twin import CameraModel

    twin = ArmTwin(scene.T_base_camera)
    try:
        twin.set_state(scene.joints, scene.width_m)
        sim_size = twin.arm_points_base()
        twin.set_camera_model(CameraModel(612.0, 612.0, 320.0, 240.0, 640, 480))
        large = twin.arm_points_base()
        with pytest.raises(ValueError, match="fx, fy, width, height > 0"):
            twin.set_camera_model(CameraModel(0.0, 612.0, 320.0, 240.0, 640, 480))
    finally:
        twin.close()
    assert 3.5 < len(large) / len(sim_size) < 4.5
    assert np.percentile(cKDTree(sim_size).query(large)[0], 95) < 0.005


def test_colour_threshold() -> None:
    from vtdp_ros.real.twin import colour_keep_mask

    rgb = np.array([[30, 140, 40], [200, 200, 200], [35, 150, 45]])
    np.testing.assert_array_equal(colour_keep_mask(rgb, [20, 120, 20], [60, 180, 70]), [False, True, False])
    assert colour_keep_mask(rgb, [], []).all()
    with pytest.raises(ValueError, match="min <= max"):
        colour_keep_mask(rgb, [60, 0, 0], [20, 255, 255])


@pytest.mark.parametrize("param", ["sensor_qos:=fast", "twin:=true"])  # twin without a camera pose
def test_bad_parameter_is_one_error_line(param: str, ros_domain: int) -> None:
    done = subprocess.run([sys.executable, "-m", "vtdp_ros.nodes.twin_merger_node", "--ros-args", "-p", param],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    lines = [line for line in done.stderr.splitlines() if "error" in line.lower()]
    assert done.returncode == 2 and len(lines) == 1 and lines[0].startswith("twin_merger_node: error: "), done.stderr
    assert "Traceback" not in done.stderr


def test_kabsch_and_calibration_file(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    truth = np.eye(4)
    truth[:3, :3] = Rotation.from_euler("xyz", [110, -5, 80], degrees=True).as_matrix()
    truth[:3, 3] = [1.05, 0.02, 0.62]
    camera = rng.uniform(-0.3, 0.3, (10, 3)) + [0, 0, 0.9]
    fitted, rms = kabsch(camera, _to_base(truth, camera))
    np.testing.assert_allclose(fitted, truth, atol=1e-9)
    assert rms < 1e-9
    path = write_camera_calibration(tmp_path / "c.yaml", fitted, rms, 10)
    np.testing.assert_allclose(load_camera_calibration(path), truth, atol=1e-6)
    with pytest.raises(ValueError, match="collinear"):
        kabsch(np.outer(np.arange(5.0), [1, 2, 3]), np.outer(np.arange(5.0), [1, 2, 3]))
    with pytest.raises(ValueError, match="at least 3"):
        kabsch(camera[:2], camera[:2])
    bad = tmp_path / "bad.yaml"
    bad.write_text("position_m: [1, 2]\nquat_xyzw: [0, 0, 0, 1]\n")
    with pytest.raises(ValueError, match=r"bad.yaml: position_m: expected a list of 3 numbers"):
        load_camera_calibration(bad)
    bad.write_text("pairs: [{camera_m: [0, 0, 1], base: [0, 0, 0]}]\n")
    with pytest.raises(ValueError, match=r"pairs\[0\].base: unknown key"):
        read_point_pairs(bad)
    # the command: a fit, and the refusal of one that does not close (pairs out of order): one line, exit 2
    pairs = tmp_path / "pairs.yaml"
    base = _to_base(truth, camera)
    pairs.write_text(yaml.safe_dump({"pairs": [{"camera_m": c.tolist(), "base_m": b.tolist()}
                                               for c, b in zip(camera, base, strict=True)]}))
    from vtdp_ros.cli import main

    assert main(["calibrate", "camera", "--points", str(pairs), "--out", str(tmp_path / "fit.yaml")]) == 0
    np.testing.assert_allclose(load_camera_calibration(tmp_path / "fit.yaml"), truth, atol=1e-6)
    pairs = tmp_path / "shuffled.yaml"
    base = _to_base(truth, camera)
    pairs.write_text(yaml.safe_dump({"pairs": [{"camera_m": c.tolist(), "base_m": b.tolist()}
                                               for c, b in zip(camera, base[::-1], strict=True)]}))
    done = subprocess.run([sys.executable, "-m", "vtdp_ros.cli", "calibrate", "camera", "--points", str(pairs),
                           "--out", str(tmp_path / "x.yaml")], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "RMS" in done.stderr


def test_pads_3_ms_apart_merge() -> None:
    """Two USB GelSights stamp their frames independently: exact pairing merged none of 50 frames 3 ms apart."""
    region = CropRegion.from_lists([-1, -1, 0], [1, 1, 1], 0.1)
    quat = np.array([0.0, 0.0, 0.0, 1.0])
    counts = {}
    for tolerance_ns, pose_by_stamp in ((0, False), (10_000_000, False), (10_000_000, True)):
        merger = TwinMerger(MergerSettings(region, 16, 8, 100, 0.0), pose_by_stamp=pose_by_stamp,
                            pair_tolerance_ns=tolerance_ns)
        merged = 0
        for k in range(50):
            t = 1_000_000_000 + k * 40_000_000
            for side, dt in (("left", 0), ("right", 3_000_000)):  # poses from kinematics at their own stamps
                merger.set_pad_pose(side, np.array([0.4, 0.02 if side == "left" else -0.02, 0.1]), quat, t + dt + 1)
            merged += merger.add_pad_points("left", t, np.zeros((3, 3))) is not None
            out = merger.add_pad_points("right", t + 3_000_000, np.zeros((3, 3)))
            if out is not None:
                merged += 1
                assert merger.merged_stamp_ns == t + 3_000_000
                # both pads, each at its own pose
                assert set(np.round(out[:, 1].astype(float), 3).tolist()) == {0.02, -0.02}
        counts[(tolerance_ns, pose_by_stamp)] = merged
    assert counts == {(0, False): 0, (10_000_000, False): 50, (10_000_000, True): 50}
    # a pad frame that lost its partner does not pair with the next one beyond the tolerance
    merger = TwinMerger(MergerSettings(region, 16, 8, 100, 0.0), pose_by_stamp=False, pair_tolerance_ns=10_000_000)
    for side in T.PAD_SIDES:
        merger.set_pad_pose(side, np.zeros(3), quat)
    assert merger.add_pad_points("left", 0, np.zeros((1, 3))) is None
    assert merger.add_pad_points("left", 40_000_000, np.zeros((1, 3))) is None
    assert merger.add_pad_points("right", 43_000_000, np.zeros((1, 3))) is not None
    assert merger.merged_stamp_ns == 43_000_000


def test_pad_poses_of_an_old_episode_are_not_reused() -> None:
    """Lockstep: sim time restarts at a reset, so a new episode's first stamps repeat the old episode's; a pose
    that paired once is spent and the new cloud waits for its own pose."""
    merger = TwinMerger(MergerSettings(CropRegion.from_lists([-1, -1, 0], [1, 1, 1], 0.1), 16, 8, 100, 0.0))
    quat = np.array([0.0, 0.0, 0.0, 1.0])
    for t in (50, 100, 150):  # episode A
        for side in T.PAD_SIDES:
            merger.set_pad_pose(side, np.array([0.4, 0.0, 0.1]), quat, t)
        merger.add_pad_points("left", t, np.zeros((1, 3)))
        assert merger.add_pad_points("right", t, np.zeros((1, 3))) is not None
    for side in T.PAD_SIDES:  # episode B, stamp 50 again: no pose of stamp 50 is left
        assert merger.add_pad_points(side, 50, np.zeros((1, 3))) is None
    merger.set_pad_pose("left", np.array([0.6, 0.0, 0.2]), quat, 50)
    out = merger.set_pad_pose("right", np.array([0.6, 0.0, 0.2]), quat, 50)
    np.testing.assert_allclose(out, [[0.6, 0.0, 0.2]] * 8, atol=1e-6)


def test_node_twin_best_effort_and_pad_tolerance(scene: SimScene, tmp_path: Path, ros_processes) -> None:  # noqa: ANN001
    """twin_merger_node as on the real graph: best-effort publishers (realsense-ros SENSOR_DATA) are received, two
    pads 3 ms apart merge, and a camera cloud without the arm (the D415 missed it) gets the twin's arm."""
    from graph.harness import Probe

    from msgs_py.topics import QosSpec, qos_profile

    calibration = write_camera_calibration(tmp_path / "camera.yaml", scene.T_base_camera, 0.0, 0)
    node = [sys.executable, "-m", "vtdp_ros.nodes.twin_merger_node", "--ros-args",
            "-p", f"camera_calibration:={calibration}", "-p", "twin:=true", "-p", "pad_pose_by_stamp:=false",
            "-p", "voxel_m:=0.005", "-p", "startup_grace_s:=30.0", "-p", "sensor_qos:=best_effort"]
    probe = Probe("twin_probe")
    try:
        probe.listen(T.POLICY_VISUAL)
        probe.listen(T.POLICY_TACTILE)
        best_effort = qos_profile(QosSpec("best_effort", "volatile", 5))
        pubs = {spec.name: probe.node.create_publisher(spec.msg_class, spec.name, best_effort)
                for spec in (T.CAMERA_POINTS, T.JOINT_STATES, T.GRIPPER_STATE, T.TCP_POSE,
                             *(getattr(T.pad_topics(s), k) for s in T.PAD_SIDES for k in ("points", "pose")))}
        ros_processes.start(node)
        assert probe.spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 60.0), \
            "twin_merger did not subscribe (best-effort publishers must match)"
        probe.spin_for(1.0)
        # every 4th point (a 1.4 MB best-effort message is fragmented over UDP and easily lost on this loaded
        # machine; the test is about QoS matching, not bandwidth)
        keep = np.flatnonzero(~scene.is_arm)[::4]
        no_arm = scene.points_camera[keep]
        cloud = pointcloud2.xyz_fields_to_msg(no_arm, {"rgb": pointcloud2.pack_rgb(scene.rgb[keep])},
                                              T.CAMERA_DEPTH_FRAME, 0)
        order = sorted(range(6), key=lambda k: scene.joint_names[k])
        quat = np.array([0.0, 0.0, 0.0, 1.0])
        frames = 10
        for _ in range(frames):
            now = time.time_ns()
            pubs[T.JOINT_STATES.name].publish(geometry.joint_state_to_msg(
                [scene.joint_names[i] for i in order], scene.joints[order], [0.0] * 6, stamp_ns=now))
            pubs[T.GRIPPER_STATE.name].publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [scene.width_m],
                                                                           stamp_ns=now))
            pubs[T.TCP_POSE.name].publish(geometry.pose_to_msg(scene.tcp_m, quat, T.BASE_FRAME, now))
            for side, dt in (("left", 0), ("right", 3_000_000)):
                pads = T.pad_topics(side)
                pubs[pads.pose.name].publish(geometry.pose_to_msg(scene.tcp_m, quat, T.BASE_FRAME, now + 7))
                pubs[pads.points.name].publish(pointcloud2.xyz_to_msg(np.array([[0.0, 0.0, -0.001]]),
                                                                      T.pad_frame(side), now + dt))
            probe.spin_for(0.05)
            cloud.header.stamp = geometry.pose_to_msg(scene.tcp_m, quat, T.BASE_FRAME, now).header.stamp
            pubs[T.CAMERA_POINTS.name].publish(cloud)
            probe.spin_for(0.25)
        probe.spin_for(2.0)
        tactile = len(probe.messages[T.POLICY_TACTILE.name])
        visual = probe.messages[T.POLICY_VISUAL.name]
        assert tactile >= frames - 1, f"{tactile} of {frames} pad pairs 3 ms apart merged"
        # the camera subscription keeps the newest frame only (real time): frames arriving while the node renders
        # the twin for the previous one are superseded, as intended
        assert len(visual) >= 3, f"{len(visual)} of {frames} best-effort camera frames"
    finally:
        probe.close()
    # the input had no arm points: those near the twin's arm in the output come from the twin
    twin = ArmTwin(scene.T_base_camera)
    try:
        twin.set_state(scene.joints, scene.width_m)
        arm = twin.arm_points_base()
    finally:
        twin.close()
    out = pointcloud2.msg_to_xyz(visual[-1])
    from_twin = cKDTree(arm).query(out)[0] < 1e-4
    real_far = cKDTree(_to_base(scene.T_base_camera, no_arm)).query(out)[0] > 0.01
    assert (from_twin & real_far).sum() >= 10, "no twin arm points in the policy cloud"
