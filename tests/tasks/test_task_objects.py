"""Object library: graspable handles, articulations that take a real pull, state readers."""

import numpy as np
import pybullet as p
import pytest

from sim_bridge import objects
from sim_bridge.world import SimWorld

PULL_S = 1.0


@pytest.fixture()
def world():
    with SimWorld(seed=0) as sim:
        yield sim


def pull(world, body, link, force_world_n, seconds=PULL_S):
    for _ in range(int(seconds / world.physics_dt_s)):
        at = objects.link_pose(world, body, link)[:3, 3]
        p.applyExternalForce(body, link, list(force_world_n), at.tolist(), p.WORLD_FRAME, physicsClientId=world.client)
        p.stepSimulation(physicsClientId=world.client)


def test_handles_fit_the_gripper_and_pads():
    for spec in (objects.LidBoxSpec(), objects.CabinetSpec()):
        across_pinch_m = spec.handle_size_m[1]
        assert 0.015 <= across_pinch_m <= 0.025
        # The pad (18.6 x 14.3 mm) must find a flat patch on the handle.
        assert max(spec.handle_size_m[0], spec.handle_size_m[2]) >= 0.0143


def test_drawer_needs_a_real_pull(world):
    cabinet = objects.add_drawer_cabinet(world, objects.CabinetSpec(slide_friction_n=3.0), (0.62, 0.1))
    assert cabinet.body_id in world.task_bodies
    pull(world, cabinet.body_id, cabinet.handle_link, [-2.0, 0, 0])              # below the runner friction
    assert cabinet.opening_m(world) < 0.002
    pull(world, cabinet.body_id, cabinet.handle_link, [-8.0, 0, 0])
    assert cabinet.opening_m(world) > 0.05
    assert cabinet.opening_m(world) <= cabinet.spec.travel_m + 1e-3           # the stop holds


def test_lid_stays_shut_and_opens_with_a_lift(world):
    box = objects.add_lid_box(world, objects.LidBoxSpec(), (0.45, -0.15))
    for _ in range(120):
        world.step_physics(1)
    assert abs(box.lid_angle_rad(world)) < 1e-3                                # its weight keeps it shut
    pull(world, box.body_id, box.handle_link, [0, 0, 0.3])
    assert box.lid_angle_rad(world) < 0.01                                     # a light touch is not enough
    pull(world, box.body_id, box.handle_link, [0, 0, 3.0], seconds=0.5)
    assert box.lid_angle_rad(world) > 0.3
    # The handle rises with the lid: its pose follows the joint.
    objects.set_joint_position(world, box.body_id, box.lid_joint, 0.0)
    closed_z = box.handle_pose(world)[2, 3]
    objects.set_joint_position(world, box.body_id, box.lid_joint, 1.0)
    assert box.handle_pose(world)[2, 3] > closed_z + 0.08


def test_ball_rests_in_the_cup_and_the_bowl_catches_it(world):
    cup = objects.add_cup_with_ball(world, objects.CupSpec(), (0.42, -0.1))
    bowl = objects.add_bowl(world, objects.BowlSpec(), (0.45, 0.12))
    for _ in range(240):
        world.step_physics(1)
    assert cup.ball_in_cup(world)
    assert np.hypot(*(cup.position(world)[:2] - [0.42, -0.1])) < 1e-3
    assert abs(cup.position(world)[2]) < 2e-3                                  # frame at the bottom, on the table
    assert cup.tilt_rad(world) < 0.01
    assert bowl.contains_point(world, bowl.position(world) + [0, 0, 0.02])
    assert not bowl.contains_point(world, bowl.position(world) + [0.1, 0, 0.02])


def test_block_frame_and_masses(world):
    block = objects.add_block(world, (0.05, 0.04, 0.03), 0.12, 0.7, (0.5, 0.0), yaw_rad=0.3)
    for _ in range(60):
        world.step_physics(1)
    assert abs(block.bottom_z_m(world)) < 1e-3 and abs(block.top_z_m(world) - 0.03) < 1e-3
    mass, friction = p.getDynamicsInfo(block.body_id, -1, physicsClientId=world.client)[:2]
    assert mass == pytest.approx(0.12) and friction == pytest.approx(0.7)
