"""D415 simulation: intrinsics round trip and the table plane in the depth cloud."""

import numpy as np
import pytest

from sim_bridge.camera import Intrinsics
from sim_bridge.world import SimWorld


@pytest.fixture(scope="module")
def world():
    with SimWorld(seed=0) as sim:
        yield sim


def test_project_unproject_round_trip():
    intrinsics = Intrinsics(306.0, 305.0, 212.3, 119.7, 424, 240)
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(-0.5, 0.5, 200), rng.uniform(-0.3, 0.3, 200), rng.uniform(0.2, 2, 200)])
    pixels = intrinsics.project(points)
    assert np.allclose(intrinsics.unproject(pixels, points[:, 2]), points, atol=1e-9)


def test_frame_matches_the_configured_profile(world):
    frame = world.capture_camera()
    profile = world.config.sensors.d415.profile
    assert frame.depth_mm.shape == (profile["height"], profile["width"]) and frame.depth_mm.dtype == np.uint16
    assert frame.rgb.shape == (profile["height"], profile["width"], 3) and frame.rgb.dtype == np.uint8
    assert frame.points_camera.shape[0] == np.count_nonzero(frame.depth_mm)
    assert np.allclose(frame.T_base_camera[:3, :3] @ frame.T_base_camera[:3, :3].T, np.eye(3))


def test_table_plane_points_lie_at_table_height_within_the_noise_model(world):
    world.reset(seed=0)
    frame = world.capture_camera()
    owners = np.asarray(world.camera.geometry_owner)
    table_geometries = np.flatnonzero(owners[:, 0] == world.table_id)
    is_table = np.isin(frame.segmentation, table_geometries) & (frame.depth_mm > 0)
    valid_depth = frame.depth_mm[frame.depth_mm > 0]
    assert is_table[frame.depth_mm > 0].shape == valid_depth.shape
    pixels_v, pixels_u = np.nonzero(is_table)
    depth_m = frame.depth_mm[is_table] / 1000.0
    points_camera = frame.intrinsics.unproject(np.column_stack([pixels_u + 0.5, pixels_v + 0.5]), depth_m)
    points_base = points_camera @ frame.T_base_camera[:3, :3].T + frame.T_base_camera[:3, 3]
    assert len(points_base) > 10000
    # z error in base = depth error x |cos| of the view ray to vertical; bound it by the depth error.
    sigma_m = world.camera.depth_noise_sigma_m(depth_m)
    tolerance_m = 4.0 * sigma_m + 0.0006  # 4 sigma + half a millimetre of quantization
    assert np.mean(np.abs(points_base[:, 2]) <= tolerance_m) > 0.999
    assert abs(np.mean(points_base[:, 2])) < 0.001
    assert np.std(points_base[:, 2]) > 0  # noise model is on by default
