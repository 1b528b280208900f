"""twin_merger_node pairs a lockstep camera frame with the TCP pose of its own stamp, even when the frame arrives
after the poses of later steps (the camera is its own process: under load its frame of step k can come after the
TCP poses of k and k+1; the merger once dropped such a frame and the graph bag lost one policy cloud)."""

from collections import deque

from vtdp_ros.nodes.twin_merger_node import _OLDER_THAN_KNOWN, TCP_POSE_HISTORY, TwinMergerNode


def _lookup(poses: list[tuple[int, str]]) -> TwinMergerNode:
    node = TwinMergerNode.__new__(TwinMergerNode)  # only the pose history: no ROS context needed
    node._tcp_poses = deque(poses, maxlen=TCP_POSE_HISTORY)
    return node


def test_a_late_frame_finds_the_pose_of_its_stamp():
    node = _lookup([(800, "p800"), (850, "p850"), (900, "p900")])
    assert node._tcp_pose_for(800) == "p800"      # two later poses arrived first: still its own pose
    assert node._tcp_pose_for(900) == "p900"


def test_between_two_state_stamps_the_earlier_pose_and_newer_frames_wait():
    node = _lookup([(800, "p800"), (850, "p850")])
    assert node._tcp_pose_for(820) == "p800"
    assert node._tcp_pose_for(860) is None        # its pose is still to come


def test_older_than_every_kept_pose_is_told_apart():
    node = _lookup([(800, "p800"), (850, "p850")])
    assert node._tcp_pose_for(700) is _OLDER_THAN_KNOWN
    assert _lookup([])._tcp_pose_for(700) is None
