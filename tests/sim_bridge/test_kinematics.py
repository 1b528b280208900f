"""UR5 kinematics: the PyBullet model (real UR5 URDF) against the CB3 DH table, and IK accuracy."""

import numpy as np
import pybullet as p
import pytest

from sim_bridge.config import load_cell_config
from sim_bridge.kinematics import DHParameters, forward_kinematics, solve_ik
from sim_bridge.transforms import pose_to_matrix
from sim_bridge.world import SimWorld

CB3_DH = {"d": [0.089159, 0, 0, 0.10915, 0.09465, 0.0823], "a": [0, -0.425, -0.39225, 0, 0, 0],
          "alpha": [np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0]}


@pytest.fixture(scope="module")
def world():
    with SimWorld(seed=0) as sim:
        yield sim


def test_config_dh_is_the_cb3_table():
    ur5 = load_cell_config().robot.ur5
    assert np.allclose(ur5.dh_d_m, CB3_DH["d"]) and np.allclose(ur5.dh_a_m, CB3_DH["a"])
    assert np.allclose(ur5.dh_alpha_rad, CB3_DH["alpha"])
    assert ur5.joint_names == ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                               "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
    assert ur5.joint_velocity_limit_rad_s == pytest.approx(np.pi, rel=1e-5)


def test_pybullet_model_matches_dh_table_at_random_configurations(world):
    dh = DHParameters.from_lists(CB3_DH["d"], CB3_DH["a"], CB3_DH["alpha"])
    rng = np.random.default_rng(1)
    robot = world.robot
    for _ in range(25):
        q = rng.uniform(-np.pi, np.pi, 6)
        robot.reset(q, 0.04)
        position, quat = robot.link_pose("tool0")
        expected = forward_kinematics(q, dh)
        assert np.linalg.norm(position - expected[:3, 3]) < 1e-3
        assert np.allclose(pose_to_matrix(position, quat)[:3, :3], expected[:3, :3], atol=1e-3)
        tcp_position, _ = robot.link_pose("tcp")
        assert np.linalg.norm(tcp_position - robot.tcp_matrix()[:3, 3]) < 1e-3


def test_ik_reaches_reachable_targets_within_2mm(world):
    robot = world.robot
    home = np.asarray(load_cell_config().robot.ur5.home_joint_positions_rad)
    rng = np.random.default_rng(2)
    for _ in range(20):
        q_goal = home + rng.uniform(-0.5, 0.5, 6)
        target = forward_kinematics(q_goal, robot.dh, robot.tcp_offset)
        q, error_m = solve_ik(target, home, robot.dh, robot.tcp_offset, iterations=200)
        reached = forward_kinematics(q, robot.dh, robot.tcp_offset)
        assert error_m < 2e-3
        assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) < 2e-3


def test_commanded_relative_motion_is_tracked_in_the_tcp_frame(world):
    world.reset(seed=0)
    start = world.robot.tcp_matrix()
    for _ in range(10):  # 10 steps of 8 mm along tool x, then settle
        world.step(np.array([0.008, 0, 0, 0, 0, 0, 0]))
    for _ in range(5):
        world.hold()
    moved = world.robot.tcp_matrix()
    expected = start[:3, 3] + start[:3, 0] * 0.08
    assert np.linalg.norm(moved[:3, 3] - expected) < 2e-3
    assert p.isConnected(world.client)
