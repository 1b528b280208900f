"""kinematics_node: pad poses from /joint_states + the gripper width agree with the simulated cell's pad links,
and the node (its own process, real DDS) publishes them on the sim's pad-pose topics."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator

import numpy as np
import pytest
from graph.harness import Probe
from ros_process_group import ProcessGroup

from msgs_py import geometry
from msgs_py import topics as T
from sim_bridge.config import load_cell_config
from sim_bridge.kinematics import DHParameters
from vtdp_ros.nodes.kinematics_node import pad_poses_base

ROBOT = load_cell_config().robot
DH = DHParameters.from_lists(ROBOT.ur5.dh_d_m, ROBOT.ur5.dh_a_m, ROBOT.ur5.dh_alpha_rad)
TCP_M = ROBOT.gripper.tcp_offset_from_tool0_m
HOME = np.asarray(ROBOT.ur5.home_joint_positions_rad)


def _angle_deg(q1: np.ndarray, q2: np.ndarray) -> float:
    return float(np.degrees(2 * np.arccos(min(1.0, abs(float(np.dot(q1, q2)))))))


def test_pad_poses_match_the_simulated_pad_links() -> None:
    from sim_bridge.world import SimWorld

    rng = np.random.default_rng(5)
    with SimWorld(seed=0) as world:
        world.reset()
        for _ in range(4):
            q = HOME + rng.uniform(-0.4, 0.4, 6)
            width = float(rng.uniform(0.0, ROBOT.gripper.width_max_m))
            world.robot.reset(q, width)
            ours = pad_poses_base(world.robot.joint_positions(), world.robot.gripper_width_m(), DH, TCP_M)
            for reading in world.read_tactile():
                position, quat = reading.pad_pose_base
                mine_p, mine_q = ours[reading.pad_name]
                assert np.linalg.norm(mine_p - position) < 1e-3, (reading.pad_name, mine_p, position)
                assert _angle_deg(mine_q, np.asarray(quat)) < 0.5


@pytest.fixture(scope="module")
def node(ros_domain: int) -> Iterator[Probe]:
    group = ProcessGroup()
    probe = Probe("kinematics_probe")
    try:
        group.start([sys.executable, "-m", "vtdp_ros.nodes.kinematics_node"], stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT, text=True)
        for side in T.PAD_SIDES:
            probe.listen(T.pad_topics(side).pose)
        yield probe
    finally:
        probe.close()
        group.kill_all()


def test_node_publishes_pad_poses_from_joint_states_and_width(node: Probe) -> None:
    probe = node
    joints = probe.publisher(T.JOINT_STATES, wait_for_subscribers_s=30)
    width_pub = probe.publisher(T.GRIPPER_STATE)
    q = HOME + np.array([0.1, -0.2, 0.15, 0.05, 0.2, -0.3])
    order = [3, 0, 5, 1, 4, 2]  # the UR driver does not publish joints in chain order
    width_pub.publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [0.03]))
    probe.spin_for(0.3)
    stamp_ns = 1_700_000_000_123_456_789
    joints.publish(geometry.joint_state_to_msg([T.UR_JOINT_NAMES[i] for i in order], q[order], stamp_ns=stamp_ns))
    left, right = (T.pad_topics(side).pose.name for side in T.PAD_SIDES)
    assert probe.spin_until(lambda: probe.messages[left] and probe.messages[right], 10)
    expected = pad_poses_base(q, 0.03, DH, TCP_M)
    for side, name in zip(T.PAD_SIDES, (left, right), strict=True):
        msg = probe.messages[name][-1]
        assert msg.header.frame_id == T.BASE_FRAME
        assert msg.header.stamp.sec == stamp_ns // 10**9 and msg.header.stamp.nanosec == stamp_ns % 10**9
        position, quat = geometry.msg_to_pose(msg)
        np.testing.assert_allclose(position, expected[side][0], atol=1e-9)
        assert _angle_deg(quat, expected[side][1]) < 1e-3
    # the two gel surfaces are the commanded width apart
    gap = np.linalg.norm(expected["left"][0] - expected["right"][0])
    assert gap == pytest.approx(0.03, abs=1e-9)
