"""policy_node and the graph path of `vtdp policy eval`: one seeded episode through the lockstep sim graph
(config/graphs/sim_policy.yaml, real DDS, twin_merger and policy_node as processes) matches the in-process
fast path step for step; stale observations stop motion; a bad checkpoint is one error line and exit 2.
Also the ROS-free runner core (vtdp_ros.policy.runner).

The checkpoint is a tiny VT-DP trained here for one epoch on a tiny zarr (actions in a realistic range).
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from graph.harness import REPO, Probe
from msgs_py import geometry, pointcloud2
from msgs_py import topics as T
from tests.policy.test_model import TINY  # the tiny model of the policy tests (train() below sets epochs=1)
from vtdp_ros.policy.dataset import STATE_DIM, Episode, write_zarr
from vtdp_ros.policy.runner import PARTS, GripperTarget, ObservationAssembler, stale_parts

SEED = 1000  # above the demo seeds
STEPS = 9  # per episode: 4.5 chunks of 2 actions, so the second episode starts mid-chunk


def _tiny_checkpoint(folder: Path, gripper_action: str = "delta", temporal_ensemble: float | None = None) -> Path:
    import dataclasses

    from vtdp_ros.policy.train import train

    rng = np.random.default_rng(0)
    episodes = []
    for e in range(4):
        steps = 30
        state = rng.uniform(-0.1, 0.1, (steps, STATE_DIM)).astype(np.float32)
        state[:, :3] += np.array([0.45, 0.0, 0.25], np.float32)  # near the home TCP
        action = np.concatenate([rng.uniform(-0.004, 0.004, (steps, 3)), rng.uniform(-0.02, 0.02, (steps, 3)),
                                 rng.uniform(-0.002, 0.002, (steps, 1))], axis=1).astype(np.float32)
        cloud = rng.uniform([0.2, -0.3, 0.0], [0.8, 0.3, 0.4], (steps, 256, 3)).astype(np.float32)
        episodes.append(Episode(f"e{e}", e, "stack", cloud, cloud[:, :128].copy(), state, action, ["grasp"] * steps))
    write_zarr(episodes, folder / "tiny.zarr")
    config = dataclasses.replace(TINY, gripper_action=gripper_action, temporal_ensemble=temporal_ensemble)
    train(config, folder / "tiny.zarr", folder / "run", epochs=1, progress=False, log=lambda *_: None)
    return folder / "run" / "policy.safetensors"


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _tiny_checkpoint(tmp_path_factory.mktemp("policy"))


# ---- the ROS-free core -----------------------------------------------------------------------------
def test_gripper_target_tracks_the_robots_target() -> None:
    """The absolute width the node sends integrates ac exactly as the robot does (bounds, width range)."""
    from sim_bridge.world import SimWorld
    from vtdp_ros.eval.closed_loop import command
    from vtdp_ros.graph.cell import SimCellCore
    from vtdp_ros.graph.config import load_safety

    tracker = GripperTarget.from_config()
    rng = np.random.default_rng(3)
    with SimWorld(seed=0) as world:
        core = SimCellCore(world, load_safety(), "lockstep")
        core.reset(None, 0)
        for ac in np.concatenate([rng.uniform(-0.012, 0.004, 25), [0.01] * 15]):  # clipped steps and both ends
            tracker.command(float(ac))
            command(core, np.array([0, 0, 0, 0, 0, 0, ac]))
            assert tracker.target_m == pytest.approx(world.robot.target_gripper_width_m(), abs=1e-12)


def test_assembler_completes_by_stamp_and_staleness() -> None:
    assembler = ObservationAssembler()
    parts = {"tcp_pose": (np.array([0.4, 0.0, 0.3]), np.array([1.0, 0.0, 0.0, 0.0])), "gripper": 0.08,
             "wrench_left": np.zeros(6), "wrench_right": np.ones(6), "point_cloud": np.zeros((256, 3)),
             "tactile_point_cloud": np.zeros((128, 3))}
    for part in PARTS[:-1]:
        assert assembler.add(part, 5, parts[part]) is None
        assert assembler.add(part, 7, parts[part]) is None  # a newer stamp in between does not mix in
    stamp, obs = assembler.add("tactile_point_cloud", 5, parts["tactile_point_cloud"])
    assert stamp == 5 and obs["state"].shape == (STATE_DIM,) and obs["state"][-6:].tolist() == [1.0] * 6
    assert 5 not in assembler.pending and 7 in assembler.pending
    assert stale_parts(assembler.newest, now_ns=7 + 10**8, stale_observation_ms=200) == []
    assert stale_parts(assembler.newest, now_ns=7 + 3 * 10**8, stale_observation_ms=200) == list(PARTS)
    with pytest.raises(ValueError, match="unknown observation part"):
        assembler.add("rgb", 1, None)


def test_assembler_and_merger_keep_the_next_episode_across_a_sim_time_restart() -> None:
    """A lockstep reset restarts sim time: the last set of an episode (stamp 9) may complete after parts of
    the next episode's first set (stamp 5) arrived; those must survive (they did not when sets were dropped
    by stamp value, and the next episode stalled)."""
    from vtdp_ros.graph.cloud_ops import CropRegion
    from vtdp_ros.graph.merger import MergerSettings, TwinMerger

    parts = {"tcp_pose": (np.array([0.4, 0.0, 0.3]), np.array([1.0, 0.0, 0.0, 0.0])), "gripper": 0.08,
             "wrench_left": np.zeros(6), "wrench_right": np.zeros(6), "point_cloud": np.zeros((256, 3)),
             "tactile_point_cloud": np.zeros((128, 3))}
    assembler = ObservationAssembler()
    for part in PARTS[:-1]:
        assembler.add(part, 9, parts[part])
    for part in PARTS[:-1]:
        assembler.add(part, 5, parts[part])
    assert assembler.add("tactile_point_cloud", 9, parts["tactile_point_cloud"])[0] == 9
    assert assembler.add("tactile_point_cloud", 5, parts["tactile_point_cloud"])[0] == 5

    region = CropRegion.from_lists([0.0, -1.0, 0.0], [1.0, 1.0, 1.0], 0.1)
    merger = TwinMerger(MergerSettings(region, 256, 16, 4096, 0.0))
    pad = np.random.default_rng(0).uniform(-0.005, 0.005, (20, 3))
    quat = np.array([0.0, 0.0, 0.0, 1.0])
    for side in T.PAD_SIDES:
        merger.add_pad_points(side, 9, pad)
    merger.set_pad_pose("left", np.array([0.4, 0.01, 0.1]), quat, 9)
    for side in T.PAD_SIDES:
        merger.add_pad_points(side, 5, pad)  # the next episode's points, before the old pose arrived
    assert merger.set_pad_pose("right", np.array([0.4, -0.01, 0.1]), quat, 9) is not None
    merger.set_pad_pose("left", np.array([0.4, 0.01, 0.1]), quat, 5)
    assert merger.set_pad_pose("right", np.array([0.4, -0.01, 0.1]), quat, 5) is not None


# ---- the graph path == the in-process fast path --------------------------------------------------------
def test_graph_episodes_match_inprocess(checkpoint: Path, ros_domain: int) -> None:
    """Same two seeded episodes both ways (graph_eval.compare_paths: the graph, then closed_loop.evaluate with its
    per-step command recorded): same steps, same commands, same TCP trajectory, same figures.

    Tolerance 1e-9 (actions in m / rad, TCP in m). Both paths build the observation from the same sim state
    (the graph's sensors are due exactly at each step's end, as the recorder samples), convert the clouds to
    float32 at the same point (PointCloud2 is float32; the in-process observer casts to float32 too) and
    carry poses, wrenches and twists as float64, so the measured difference is 0."""
    from vtdp_ros.eval.graph_eval import compare_paths

    out = compare_paths("OS", "vtdp", checkpoint, SEED, STEPS, threads=1, episodes=2)
    assert out["graph_episode_steps"] == [STEPS, STEPS] and out["inprocess_steps"] == 2 * STEPS
    assert out["max_action_diff"] <= 1e-9 and out["max_tcp_diff_m"] <= 1e-9, out
    tcp = np.array(out["trace"]["graph"]["tcp_m"])
    assert np.linalg.norm(tcp[-1] - tcp[0]) > 1e-3, "the policy did not move the robot: the comparison is empty"
    assert all(out["same_figures"].values()), out["same_figures"]
    assert out["graph"]["seeds"] == [SEED, SEED + 1] and out["graph"]["dropped_commands"] >= 1
    assert out["graph"]["via"] == "graph" and out["graph"]["inference_hz"] > 0 and out["graph_wall_s"] < 120


def test_graph_matches_inprocess_with_a_gripper_target_checkpoint(tmp_path: Path, ros_domain: int) -> None:
    """gripper_action "target": policy_node turns the predicted width into the delta with its tracked target, the
    in-process loop with the robot's; the same commands and trajectory both ways (two episodes: the tracked target
    restarts with the second). The checkpoint also ensembles its predictions (temporal_ensemble, its config's
    setting: both paths' default), so the kept chunks restart with the episode too."""
    from vtdp_ros.eval.graph_eval import compare_paths

    out = compare_paths("OS", "vtdp", _tiny_checkpoint(tmp_path, "target", 0.0), SEED, STEPS, threads=1, episodes=2)
    assert out["graph_episode_steps"] == [STEPS, STEPS] and out["inprocess_steps"] == 2 * STEPS
    assert out["max_action_diff"] <= 1e-9 and out["max_tcp_diff_m"] <= 1e-9, out
    widths = np.array(out["trace"]["graph"]["actions"])[:, 6]
    assert np.ptp(widths) > 1e-4, "the gripper commands did not change: the comparison is empty"


# ---- stale observations, bad checkpoints ---------------------------------------------------------------
def _node_argv(*params: str) -> list[str]:
    argv = [sys.executable, "-m", "vtdp_ros.nodes.policy_node", "--ros-args"]
    for item in params:
        argv += ["-p", item]
    return argv


def test_stale_observation_stops_motion(checkpoint: Path, ros_processes) -> None:  # noqa: ANN001
    """Real-time mode: fresh observations -> policy commands; the visual cloud stops -> zero twists and STALE."""
    ros_processes.start(_node_argv(f"checkpoint:={checkpoint}", "mode:=realtime", "stale_observation_ms:=300.0",
                                   "diagnostics_period_s:=0.2"))
    probe = Probe("policy_stale_probe")
    try:
        probe.listen(T.TWIST_CMD)
        probe.listen(T.DIAGNOSTICS)
        pubs = {spec.name: probe.publisher(spec, wait_for_subscribers_s=60) for spec in
                (T.TCP_POSE, T.GRIPPER_STATE, T.POLICY_VISUAL, T.POLICY_TACTILE,
                 *(T.pad_topics(side).contact for side in T.PAD_SIDES))}
        rng = np.random.default_rng(0)
        visual = rng.uniform([0.2, -0.3, 0.0], [0.8, 0.3, 0.4], (256, 3)).astype(np.float32)

        def publish(with_visual: bool) -> None:
            stamp = time.time_ns()
            pubs[T.TCP_POSE.name].publish(geometry.pose_to_msg([0.45, 0.0, 0.25], [1.0, 0, 0, 0], T.BASE_FRAME, stamp))
            pubs[T.GRIPPER_STATE.name].publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [0.08], stamp_ns=stamp))
            for side in T.PAD_SIDES:
                msg = geometry.contact_to_wrench_msg(0.0, [0.0, 0.0], 0.0, T.pad_frame(side), stamp)
                pubs[T.pad_topics(side).contact.name].publish(msg)
            pubs[T.POLICY_TACTILE.name].publish(pointcloud2.xyz_to_msg(visual[:128], T.BASE_FRAME, stamp))
            if with_visual:
                pubs[T.POLICY_VISUAL.name].publish(pointcloud2.xyz_to_msg(visual, T.BASE_FRAME, stamp))

        def run(seconds: float, with_visual: bool) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                publish(with_visual)
                probe.spin_for(0.05)

        def policy_status():  # noqa: ANN202
            mine = [s for m in probe.messages[T.DIAGNOSTICS.name] for s in m.status if s.hardware_id == "policy"]
            return mine[-1] if mine else None

        run(3.0, True)
        moving = [geometry.msg_to_twist(m) for m in probe.messages[T.TWIST_CMD.name]]
        assert len(moving) >= 20 and any(np.abs(np.concatenate(t)).max() > 1e-4 for t in moving[-10:])
        assert policy_status() is not None and policy_status().message == "ok"
        probe.clear()
        run(0.5, False)  # over the 300 ms limit: the last commands must be holds
        run(1.0, False)
        twists = [(m.header.stamp.sec, np.concatenate(geometry.msg_to_twist(m))) for m in
                  probe.messages[T.TWIST_CMD.name]]
        assert len(twists) >= 10 and all(np.abs(t).max() == 0.0 for _, t in twists[-10:]), twists[-10:]
        status = policy_status()
        assert status is not None and status.message == "STALE: point_cloud", status
        probe.clear()
        run(1.0, True)  # back: commands again
        assert policy_status() is not None and policy_status().message == "ok"
    finally:
        probe.close()


@pytest.mark.parametrize("kind", ["missing", "corrupt"])
def test_bad_checkpoint_is_one_error_line_and_exit_2(kind: str, tmp_path: Path, ros_domain: int) -> None:
    path = tmp_path / "policy.safetensors"
    if kind == "corrupt":
        path.write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{broken" + bytes(64))
    done = subprocess.run(_node_argv(f"checkpoint:={path}"), cwd=REPO, capture_output=True, text=True, timeout=120)
    lines = [line for line in done.stderr.splitlines() if line.strip() and "Warning" not in line
             and "warn(" not in line and "pybullet build" not in line]
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    expected = "checkpoint not found" if kind == "missing" else "not a readable safetensors checkpoint"
    errors = [line for line in lines if line.startswith("policy_node: error:")]
    assert len(errors) == 1 and expected in errors[0] and str(path) in errors[0], done.stderr


def test_rgb_checkpoint_is_refused(tmp_path: Path, ros_domain: int) -> None:
    """The node serves point-cloud methods; an RGB method is refused with a clear line (exit 2)."""
    from vtdp_ros.policy.checkpoint import save_checkpoint
    from vtdp_ros.policy.policy import make_policy

    shapes = {"point_cloud": [256, 3], "tactile_point_cloud": [128, 3], "state": [STATE_DIM], "action": [7],
              "img": [32, 32, 3]}
    policy = make_policy(dataclasses.replace(TINY, method="rgb"), shapes)
    path = save_checkpoint(tmp_path / "rgb.safetensors", policy, policy)
    done = subprocess.run(_node_argv(f"checkpoint:={path}"), cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "reads RGB" in done.stderr and "Traceback" not in done.stderr, done.stderr


@pytest.mark.parametrize("param", ["mode:=fast", "device:=tpu", "stale_observation_ms:=0.0",
                                   "temporal_ensemble:=-2"])
def test_bad_parameter_is_one_error_line_and_exit_2(param: str, checkpoint: Path, ros_domain: int) -> None:
    done = subprocess.run(_node_argv(f"checkpoint:={checkpoint}", param), cwd=REPO, capture_output=True, text=True,
                          timeout=120)
    errors = [line for line in done.stderr.splitlines() if line.startswith("policy_node: error: parameter")]
    assert done.returncode == 2 and len(errors) == 1 and "Traceback" not in done.stderr, done.stderr


def test_graph_eval_names_a_dead_process(checkpoint: Path, ros_domain: int, tmp_path: Path) -> None:
    """policy_node refusing its parameters ends the graph evaluation with the process and its exit code."""
    from vtdp_ros.eval.graph_eval import GRAPH, evaluate_graph

    graph = tmp_path / "broken.yaml"
    graph.write_text((REPO / GRAPH).read_text().replace("    mode: lockstep\n", "    mode: fast\n"))
    with pytest.raises(RuntimeError, match=r"graph process died: policy \(exit 2\)"):
        evaluate_graph("OS", "vtdp", checkpoint, 1, SEED, 3, graph=str(graph))
