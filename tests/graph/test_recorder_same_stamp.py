"""recorder_node: a later message of a topic with the same header stamp replaces the earlier one in the bag.

In the lockstep graph a second reset of the same scene repeats the first one's stamps, and under load a message
of the first reset can still reach the recorder after the episode's start (tests/datagen/test_via_graph.py saw
two policy clouds stamped 0.5 s once). A sensor publishes one message per stamp, so the newer one is the
episode's; the replacement is counted in recorder_closed's ``dropped.replaced_same_stamp``. Latched state that
reaches the recorder only after an episode's start is written into it, once."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from ros_process_group import ProcessGroup
from rosbags.highlevel import AnyReader

from graph.harness import Probe
from msgs_py import pointcloud2, semantic
from msgs_py import topics as T


def _events(probe: Probe, kind: str) -> list[semantic.EpisodeEvent]:
    decoded = [semantic.decode(m, expected=semantic.EpisodeEvent) for m in probe.messages[T.EPISODE_EVENTS.name]]
    return [e for e in decoded if e.event == kind]


def test_a_repeated_stamp_keeps_the_newer_message(ros_processes: ProcessGroup, tmp_path: Path) -> None:
    log = open(tmp_path.parent / f"{tmp_path.name}_recorder.log", "w")  # noqa: SIM115 - closed below
    probe = Probe("same_stamp_probe")
    probe.listen(T.EPISODE_EVENTS)
    try:
        ros_processes.start([sys.executable, "-m", "vtdp_ros.nodes.recorder_node", "--ros-args", "-p",
                             f"out_dir:={tmp_path}"], stdout=log, stderr=subprocess.STDOUT)
        events = probe.publisher(T.EPISODE_EVENTS, wait_for_subscribers_s=60, subscriber_nodes=("recorder",))
        clouds = probe.publisher(T.POLICY_VISUAL, wait_for_subscribers_s=60, subscriber_nodes=("recorder",))
        events.publish(semantic.encode(semantic.EpisodeEvent("start", "same_stamp", task="none", seed=0)))
        assert probe.spin_until(lambda: _events(probe, "recorder_opened"), 30)
        for stamp_ns, value in ((500_000_000, 1.0), (500_000_000, 2.0), (550_000_000, 3.0)):
            clouds.publish(pointcloud2.xyz_to_msg(np.full((4, 3), value, np.float32), T.BASE_FRAME, stamp_ns))
            probe.spin_for(0.1)
        probe.spin_for(0.5)
        events.publish(semantic.encode(semantic.EpisodeEvent("end", "same_stamp", task="none", seed=0)))
        assert probe.spin_until(lambda: _events(probe, "recorder_closed"), 60)
        closed = _events(probe, "recorder_closed")[0]
    finally:
        probe.close()
        log.close()
    assert closed.info["finished"] and closed.info["counts"][T.POLICY_VISUAL.name] == 2
    assert closed.info["dropped"]["replaced_same_stamp"] == {T.POLICY_VISUAL.name: 1}
    with AnyReader([tmp_path / "same_stamp"]) as reader:
        conns = [c for c in reader.connections if c.topic == T.POLICY_VISUAL.name]
        read = [(stamp, pointcloud2.msg_to_xyz(reader.deserialize(raw, c.msgtype)))
                for c, stamp, raw in reader.messages(connections=conns)]
    assert [stamp for stamp, _ in read] == [500_000_000, 550_000_000]
    assert np.all(read[0][1] == 2.0) and np.all(read[1][1] == 3.0)  # the newer of the two stamped 0.5 s


def test_latched_state_that_arrives_after_the_start_is_written_once(ros_domain: int, tmp_path: Path) -> None:
    """The camera extrinsic is latched and published once, long before an episode: when it reaches the recorder
    only after the start event (a loaded CI run: the graph bag had none), it is still the episode's state."""
    import rclpy
    from rclpy.serialization import serialize_message

    from msgs_py import geometry
    from vtdp_ros.nodes.recorder_node import RecorderNode

    rclpy.init(args=["--ros-args", "-p", f"out_dir:={tmp_path}"])
    try:
        node = RecorderNode()
        try:
            start = semantic.encode(semantic.EpisodeEvent("start", "late_latched", task="none", seed=0))
            node._on_event(start, {"source_timestamp": 2_000_000_000})
            pose = geometry.pose_to_msg([0.1, 0.2, 0.3], [0.0, 0.0, 0.0, 1.0], T.BASE_FRAME, 400_000_000)
            extrinsic = serialize_message(pose)
            for _ in range(2):  # published at 1 s, before the start; delivered (twice) after it
                node._on_raw(T.CAMERA_EXTRINSICS.name, extrinsic, {"source_timestamp": 1_000_000_000})
            end = semantic.encode(semantic.EpisodeEvent("end", "late_latched", task="none", seed=0))
            node._on_event(end, {"source_timestamp": 3_000_000_000})
            node._finalize_now()
        finally:
            node.close()
            node.destroy_node()
    finally:
        rclpy.shutdown()
    with AnyReader([tmp_path / "late_latched"]) as reader:
        stamps = [stamp for c, stamp, _ in reader.messages() if c.topic == T.CAMERA_EXTRINSICS.name]
    assert stamps == [400_000_000]
