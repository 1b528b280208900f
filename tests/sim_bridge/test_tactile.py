"""GelSight Mini simulation: contact patches, depth, and the force decomposition per pad."""

import numpy as np
import pybullet as p
import pytest

from sim_bridge.config import load_cell_config
from sim_bridge.transforms import quat_to_matrix
from sim_bridge.world import SimWorld


@pytest.fixture(scope="module")
def world():
    with SimWorld(seed=0) as sim:
        yield sim


def _squeeze_to(world: SimWorld, width_m: float, settle_steps: int = 12) -> None:
    """Drive the commanded gripper width to width_m (in bounded steps), then let it settle."""
    for _ in range(60):
        delta = width_m - world.robot.target_gripper_width_m()
        if abs(delta) < 1e-9:
            break
        world.step(np.array([0, 0, 0, 0, 0, 0, delta]))
    for _ in range(settle_steps):
        world.hold()


def _static_object_at_tcp(world: SimWorld, kind: str, size: float) -> int:
    world.reset(seed=0)
    tcp = world.robot.tcp_matrix()[:3, 3].tolist()
    if kind == "box":
        body = world.add_box([0.04, size, 0.04], tcp, mass_kg=0.0)
    else:
        body = world.add_sphere(size, tcp, mass_kg=0.0)
    world.task_bodies.append(body)
    return body


def test_no_contact_gives_empty_cloud_and_zero_forces(world):
    world.reset(seed=0)
    for reading in world.read_tactile():
        assert reading.points_pad.shape == (0, 3) and reading.points_base.shape == (0, 3)
        assert reading.normal_force_n == 0.0 and np.all(reading.shear_force_n == 0) and reading.torque_nm == 0
        assert not reading.depth_image.any()
        assert reading.depth_image.shape == tuple(world.config.sensors.gelsight_mini.taxel_grid)


def test_flat_box_gives_a_patch_covering_the_contact_area(world):
    # A 10 mm wide slab across a 14.3 mm wide pad: the patch must cover ~10/14.3 of the taxels.
    _static_object_at_tcp(world, "box", 0.03)
    gel = world.config.sensors.gelsight_mini
    _squeeze_to(world, 0.026)
    wide = world.read_tactile()
    for reading in wide:
        assert reading.points_pad.shape[0] == reading.depth_image.size  # box larger than the pad
        assert np.all(reading.depth_m > 0) and np.all(reading.depth_m <= gel.gel_thickness_m)
    world.reset(seed=0)
    tcp = world.robot.tcp_matrix()[:3, 3]
    slab_width_m = 0.010
    world.task_bodies.append(world.add_box([slab_width_m, 0.03, 0.04], tcp.tolist(), mass_kg=0.0))
    _squeeze_to(world, 0.026)
    for reading in world.read_tactile():
        fraction = reading.points_pad.shape[0] / reading.depth_image.size
        assert fraction == pytest.approx(slab_width_m / gel.sensing_area_m[1], abs=0.1)
        # The patch lies where the slab is: |pad y| <= half the slab width (+ one taxel).
        assert np.all(np.abs(reading.points_pad[:, 1]) <= slab_width_m / 2 + 0.001)


def test_sphere_gives_a_circular_patch_growing_with_depth(world):
    radius_m = 0.02
    _static_object_at_tcp(world, "sphere", radius_m)
    radii = []
    for width_m in (0.039, 0.034, 0.028):
        _squeeze_to(world, width_m)
        reading = world.read_tactile()[0]
        points = reading.points_pad[:, :2]
        assert len(points) > 3
        centre = points.mean(axis=0)
        extent = points.max(axis=0) - points.min(axis=0)
        assert extent[0] == pytest.approx(extent[1], rel=0.35)  # round, not a strip
        radii.append(np.sqrt(len(points) * _taxel_area(world) / np.pi))
        assert np.linalg.norm(centre) < 0.002
        assert reading.depth_m.max() == pytest.approx(reading.depth_image.max())
    assert radii[0] < radii[1] < radii[2]


def _taxel_area(world: SimWorld) -> float:
    gel = world.config.sensors.gelsight_mini
    return gel.sensing_area_m[0] * gel.sensing_area_m[1] / (gel.taxel_grid[0] * gel.taxel_grid[1])


def test_normal_force_grows_monotonically_with_squeeze(world):
    _static_object_at_tcp(world, "box", 0.04)
    forces = []
    for width_m in (0.039, 0.037, 0.035, 0.033, 0.031):
        _squeeze_to(world, width_m)
        readings = world.read_tactile()
        forces.append([r.normal_force_n for r in readings])
    forces = np.asarray(forces)
    assert np.all(forces[0] > 0)
    assert np.all(np.diff(forces, axis=0) > 0)


def test_tangential_pull_produces_shear_in_the_pull_direction(world):
    _static_object_at_tcp(world, "box", 0.04)
    _squeeze_to(world, 0.032)
    for _ in range(6):  # pull the gripper up (world +z = tool -z) against the static box
        world.step(np.array([0, 0, -0.004, 0, 0, 0, 0]))
    pull_base = np.array([0.0, 0.0, 1.0])
    for reading in world.read_tactile():
        pull_pad = quat_to_matrix(reading.pad_pose_base[1]).T @ pull_base
        shear = reading.shear_force_n
        assert np.dot(shear, pull_pad[:2]) > 0.5 * np.linalg.norm(shear) > 0
        assert np.linalg.norm(shear) > 0.5


def _sphere_penetration_m(world: SimWorld, body: int, radius_m: float, pad: str) -> float:
    """Geometric penetration of a sphere into a pad's undeformed gel surface (pad frame z = gel normal)."""
    centre = np.asarray(p.getBasePositionAndOrientation(body, physicsClientId=world.client)[0])
    origin, quat = world.robot.link_pose(f"{pad}_gelsight_pad")
    height_m = float((quat_to_matrix(quat).T @ (centre - origin))[2])
    return radius_m - height_m


def test_sphere_depth_equals_its_geometric_penetration_up_to_the_gel_thickness(world):
    radius_m = 0.02
    body = _static_object_at_tcp(world, "sphere", radius_m)
    gel = world.config.sensors.gelsight_mini
    pairs = []
    for width_m in (0.036, 0.030, 0.024, 0.018, 0.012, 0.008, 0.004):
        _squeeze_to(world, width_m, settle_steps=15)
        reading = world.read_tactile()[0]
        pairs.append((_sphere_penetration_m(world, body, radius_m, reading.pad_name), float(reading.depth_m.max())))
    pairs = np.asarray(pairs)
    within = pairs[pairs[:, 0] <= gel.gel_thickness_m]
    assert within[:, 0].max() > 0.85 * gel.gel_thickness_m  # the presses reach close to the full 3 mm
    # Linear to the full thickness: no jump to 3 mm once the sphere is ~2 mm deep (the old ray margin bug).
    assert np.allclose(within[:, 1], within[:, 0], atol=1e-4)
    deeper = pairs[pairs[:, 0] > gel.gel_thickness_m]
    assert np.all(deeper[:, 1] == pytest.approx(gel.gel_thickness_m))  # beyond it: saturated, not more


@pytest.mark.parametrize("grip_force_n", [3.0, 8.0])
def test_box_and_sphere_at_the_same_force_follow_one_winkler_stiffness(grip_force_n):
    # The finger drive saturates at max_grip_force_n when commanded far inside the object, so both shapes
    # are pressed with exactly that force. The gel must obey normal force = k_w * integral(depth dA) for
    # both, whatever number of contact points PyBullet reports (a box face: 4, a sphere: 1).
    config = load_cell_config()
    config.robot.gripper.max_grip_force_n = grip_force_n
    gel = config.sensors.gelsight_mini
    forces, predictions, depths = {}, {}, {}
    with SimWorld(config, seed=0) as world:
        for kind, size_m in (("box", 0.04), ("sphere", 0.02)):
            _static_object_at_tcp(world, kind, size_m)
            _squeeze_to(world, 0.0, settle_steps=20)
            readings = world.read_tactile()
            forces[kind] = np.array([r.normal_force_n for r in readings])
            predictions[kind] = np.array([gel.winkler_stiffness_n_m3 * r.depth_image.sum() * _taxel_area(world)
                                          for r in readings])
            depths[kind] = max(float(r.depth_m.max()) for r in readings)
    for kind in forces:
        assert forces[kind] == pytest.approx(grip_force_n, rel=0.1), kind  # pressed with the drive's force
        assert predictions[kind] == pytest.approx(forces[kind], rel=0.15), kind
    assert depths["sphere"] > 1.5 * depths["box"]  # the sphere's smaller patch sinks deeper at the same force
