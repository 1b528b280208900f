"""The graph path of ``vtdp policy eval --via graph``: policy_node drives the lockstep sim graph over DDS.

Processes: this one runs the sim cell's nodes (sim_robot + sim_tactile + sim_depth_camera over one SimWorld,
exactly as sim_cell_node composes them) and judges each episode from the task's privileged state, the same
way vtdp_ros.eval.closed_loop does; twin_merger_node and policy_node run as their own processes with the
parameters of config/graphs/sim_policy.yaml. Episodes are reset through the sim_robot parameters and
/sim/reset (CellClient.reset). Only the policy's commands move the robot: a command is executed when it is
stamped with the newest observation's stamp (policy_node stamps each command with the observation it
answers), so a late command can never leak into the next episode, and nothing runs once an episode is over.
"""

from __future__ import annotations

import collections
import os
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads: spinning OpenMP threads collapse here

from vtdp_ros.eval.closed_loop import (  # noqa: E402
    DEMO_SEEDS,
    checkpoint_demo_seeds,
    note_subgoals,
    stop_record,
    summarize,
)

GRAPH = "config/graphs/sim_policy.yaml"
IN_PROCESS = ("sim_cell",)  # graph processes this evaluator runs itself


def evaluate_graph(task: str, method: str, checkpoint: Path, episodes: int, seed: int, max_steps: int | None = None,
                   threads: int = 1, graph: str = GRAPH, step_timeout_s: float = 60.0,
                   trace: bool = False, episode_end: Any = None) -> dict[str, Any]:
    """The eval JSON of ``vtdp policy eval --via graph`` (plus ``via``, ``steps_per_s``; ``trace``: per-step
    actions and TCP positions under ``episodes_trace``; ``episode_end(world, result)``: called after each
    episode with the world still in its end state, e.g. to render it)."""
    from vtdp_ros.graph.config import load_graph, ros_params_yaml
    from vtdp_ros.graph.ros_env import configure_ros_env
    from vtdp_ros.graph.supervisor import Supervisor
    from vtdp_ros.policy.checkpoint import load_policy
    from vtdp_ros.policy.policy import model_method

    overlap = sorted(set(range(seed, seed + episodes)) & set(DEMO_SEEDS))
    if overlap:
        raise ValueError(f"--seed {seed}: evaluation seeds {overlap[0]}..{overlap[-1]} overlap the demo seeds "
                         f"{DEMO_SEEDS.start}..{DEMO_SEEDS.stop - 1}; use --seed >= {DEMO_SEEDS.stop}")
    policy = load_policy(checkpoint)  # a bad checkpoint fails here, before any process starts
    if model_method(method) != policy.config.method:
        raise ValueError(f"--method {method} needs a {model_method(method)} checkpoint; {checkpoint} is "
                         f"{policy.config.method}")
    trained = sorted(set(range(seed, seed + episodes)) & set(checkpoint_demo_seeds(checkpoint)))
    if trained:
        raise ValueError(f"--seed {seed}: evaluation seeds {trained[0]}..{trained[-1]} include scene seeds of "
                         f"{checkpoint}'s training demos; use seeds above them")
    config = load_graph(graph)
    lease = None
    if "ROS_DOMAIN_ID" not in os.environ:  # a domain of our own (tests and users may set theirs)
        from vtdp_ros.graph.ros_env import DomainLease

        lease = DomainLease()
        os.environ["ROS_DOMAIN_ID"] = str(lease.domain_id)
    configure_ros_env(config.ros_env)
    parameters = {node: dict(values) for node, values in config.parameters.items() if node != "launcher"}
    parameters.setdefault("policy", {}).update(checkpoint=str(Path(checkpoint).resolve()), threads=int(threads),
                                               seed=int(seed))
    with tempfile.TemporaryDirectory(prefix="vtdp_graph_eval_") as folder:
        params_file = Path(folder) / "params.yaml"
        params_file.write_text(ros_params_yaml(parameters))
        supervisor = Supervisor()
        try:
            for process in config.processes:
                if process.name not in IN_PROCESS:
                    supervisor.start(process, params_file)
            figures = _run(task, method, episodes, seed, max_steps, params_file, supervisor, step_timeout_s, trace,
                           episode_end)
            # what policy_node executes of each chunk (its parameters; 0 / '': the checkpoint's), by its own rules
            from vtdp_ros.policy.runner import PolicyRunner, temporal_ensemble_setting

            probe = PolicyRunner(policy, int(parameters["policy"].get("n_action_steps", 0)) or None,
                                 temporal_ensemble_setting(str(parameters["policy"].get("temporal_ensemble", ""))))
            return {**figures, "n_action_steps": probe.n_action_steps, "temporal_ensemble": probe.temporal_ensemble}
        finally:
            supervisor.shutdown(config.shutdown_grace_s)
            if lease is not None:
                lease.release()
                del os.environ["ROS_DOMAIN_ID"]


def _run(task: str, method: str, episodes: int, seed: int, max_steps: int | None, params_file: Path,
         supervisor: Any, step_timeout_s: float, trace: bool, episode_end: Any = None) -> dict[str, Any]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from sim_bridge.world import SimWorld
    from vtdp_ros.datagen.recording import load_datagen_config

    # the default context: the sim nodes (SimRobotNode & co.) are created in it; the params file reaches them
    if rclpy.ok():
        raise RuntimeError("graph evaluation needs rclpy's default context, and it is already initialised")
    rclpy.init(args=["vtdp_policy_eval", "--ros-args", "--params-file", str(params_file)])
    context = rclpy.get_default_context()
    executor = SingleThreadedExecutor()
    nodes: list[Any] = []
    try:
        with SimWorld(seed=seed) as world:
            robot, nodes, client, diag = _build(world, context, executor, load_datagen_config().contact_threshold_n)
            _wait_ready(robot, client, diag, supervisor, executor, nodes=nodes)
            results, started, steps = [], time.perf_counter(), 0
            for i in range(episodes):
                robot.begin(max_steps or None, trace)
                client.reset(task, seed + i)
                _spin_episode(robot, supervisor, executor, step_timeout_s)
                results.append(robot.result(seed + i))
                steps += results[-1]["steps"]
                if episode_end is not None:
                    episode_end(world, results[-1])
            wall_s = time.perf_counter() - started
            hz = _policy_inference_hz(diag, executor)
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
    figures = summarize(task, method, results)
    figures.update(inference_hz=hz, via="graph", steps_per_s=round(steps / wall_s, 2) if wall_s > 0 else None,
                   dropped_commands=robot.dropped, episode_steps=[r["steps"] for r in results])
    if trace:
        figures["episodes_trace"] = [{"seed": r["seed"], "actions": r["actions"], "tcp_m": r["tcp_m"]}
                                     for r in results]
    return figures


def _build(world: Any, context: Any, executor: Any, contact_threshold_n: float) -> tuple:
    """The sim cell's nodes (as sim_cell_node.build, with the judging robot), a CellClient and a diagnostics
    listener, all in one executor."""
    import numpy as np
    from rclpy.node import Node

    from msgs_py import topics as T
    from msgs_py.stamps import time_to_ns
    from sim_bridge.contacts import ForceStatistics
    from vtdp_ros.nodes.cell_client import CellClient
    from vtdp_ros.nodes.sim_depth_camera_node import SimDepthCameraNode
    from vtdp_ros.nodes.sim_robot_node import SimRobotNode
    from vtdp_ros.nodes.sim_tactile_node import SimTactileNode

    class JudgedRobot(SimRobotNode):
        """sim_robot that executes only the answer to its newest observation and judges the episode."""

        def __init__(self) -> None:
            super().__init__(world)
            self.episode: dict[str, Any] | None = None
            self.dropped = 0
            self._report: Any = None
            self._report_flags: list[str] = []

        def begin(self, max_steps: int | None, keep_trace: bool) -> None:
            # "reset": False until this episode's reset ran: a late answer to the previous episode's last
            # observation (stamped with the still newest stamp) must not step the old scene as this episode's
            # first step (seen under load: the second episode began with a step of the first one's world)
            self.episode = {"max_steps": max_steps, "steps": 0, "done": False, "success": False, "stop": None,
                            "forces": [], "hand": ForceStatistics(), "flags": collections.Counter(),
                            "trace": keep_trace, "actions": [], "tcp_m": [], "reset": False, "subgoals": {},
                            "subgoals_now": {}}

        def _on_reset(self, request, response):  # noqa: ANN001, ANN201
            response = super()._on_reset(request, response)
            if self.episode is not None and response.success:
                self.episode["reset"] = True
            return response

        def _on_twist(self, msg) -> None:  # noqa: ANN001
            ep = self.episode
            if (ep is None or ep["done"] or not ep["reset"]
                    or time_to_ns(msg.header.stamp) != self.stamp_ns()):
                self.dropped += 1  # not the answer to the newest observation, or the episode is over
                return
            # the pads' forces of the observation this command answers (closed_loop: per observation)
            ep["forces"] += [float(r.normal_force_n) for r in self.core.tactile()
                             if float(r.normal_force_n) > contact_threshold_n]
            super()._on_twist(msg)
            ep["steps"] += 1
            ep["max_steps"] = ep["max_steps"] or int(world.task.max_steps)
            ep["hand"].add(world.last_contacts)
            ep["subgoals_now"] = note_subgoals(world.task, ep["subgoals"])
            if self._report is not None:
                ep["flags"].update(f for f in self._report_flags if not f.startswith("clipped_"))
                if ep["trace"]:
                    ep["actions"].append(np.asarray(self._report.requested, float).tolist())
            if ep["trace"]:
                ep["tcp_m"].append(np.asarray(world.robot.tcp_pose()[0], float).tolist())
            if world.protective_stop_event is not None:
                ep["stop"], ep["done"] = stop_record(world, ep["steps"]), True
            elif world.task.success():
                ep["success"], ep["done"] = True, True
            elif ep["steps"] >= ep["max_steps"]:
                ep["done"] = True

        def _after_step(self, report, force: bool = False) -> None:  # noqa: ANN001
            self._report = report
            # the step's own flags, as in-process; sim_robot then appends its protective-stop latch flag
            self._report_flags = list(report.flags) if report is not None else []
            super()._after_step(report, force)

        def result(self, seed: int) -> dict[str, Any]:
            ep = self.episode
            assert ep is not None
            return {"seed": seed, "success": ep["success"], "steps": ep["steps"], "contact_forces_n": ep["forces"],
                    "hand_step_means_n": list(ep["hand"].contact_step_means_n),
                    "max_hand_force_n": ep["hand"].max_hand_force_n, "protective_stop": ep["stop"],
                    "predict_s": [], "safety_flags": dict(ep["flags"]), "actions": ep["actions"],
                    "tcp_m": ep["tcp_m"], "subgoals_reached": ep["subgoals"],
                    "subgoals_at_end": ep["subgoals_now"]}

    robot = JudgedRobot()
    nodes = [robot, SimTactileNode(robot), SimDepthCameraNode(robot)]
    driver = Node("policy_eval", context=context)
    nodes.append(driver)
    for node in nodes:
        executor.add_node(node)
    client = CellClient(driver, executor, robot.core.control_dt_s, robot.core.tcp_offset_m)
    diag: dict[str, Any] = {"values": {}}

    def on_diagnostics(msg) -> None:  # noqa: ANN001
        for status in msg.status:
            if status.hardware_id == "policy":
                diag["values"] = {kv.key: kv.value for kv in status.values}

    from vtdp_ros.nodes.common import subscription

    diag["sub"] = subscription(driver, T.DIAGNOSTICS, on_diagnostics)
    diag["visual"] = driver.create_subscription(T.POLICY_VISUAL.msg_class, T.POLICY_VISUAL.name, lambda m: None, 1,
                                                raw=True)  # only to see the merger's publisher
    return robot, nodes, client, diag


def _check_alive(supervisor: Any) -> None:
    dead = [c for c in supervisor.children if c.proc.poll() is not None]
    if dead:
        raise RuntimeError("graph process died: " + ", ".join(f"{c.config.name} (exit {c.proc.returncode})"
                                                              for c in dead))


def _wait_ready(robot: Any, client: Any, diag: dict[str, Any], supervisor: Any, executor: Any,
                timeout_s: float = 180.0, nodes: Any = ()) -> None:
    """Until the policy commands the robot, hears its state and events, and the merger is up (a process that dies
    ends the wait at once; the time-out only bounds a slow start: 90 s was too short on a crowded 2-core host).

    The sim nodes here (``nodes``) publish the observations: their publishers must have matched those subscribers
    too. Graph discovery is seen before the publisher side matches, and in lockstep an observation lost to a late
    match is never sent again (a loaded CI run waited 60 s for the first policy command)."""
    from msgs_py import topics as T

    deadline = time.monotonic() + timeout_s
    node = client.node
    pads = [T.pad_topics(side) for side in T.PAD_SIDES]
    # topic -> subscribers it needs: merger (camera, pads, TCP), policy (state, wrenches, clouds, events), us
    needs = {T.CAMERA_POINTS.name: 1, T.TCP_POSE.name: 3, T.GRIPPER_STATE.name: 2, T.POLICY_VISUAL.name: 2,
             T.POLICY_TACTILE.name: 1, T.EPISODE_EVENTS.name: 1}
    for pad in pads:
        needs.update({pad.points.name: 1, pad.pose.name: 1, pad.contact.name: 2})

    local = {pub.topic_name: pub for sim_node in nodes for pub in getattr(sim_node, "publishers", [])
             if pub.topic_name in needs}

    def ready() -> bool:
        return (node.count_publishers(T.TWIST_CMD.name) >= 2 and node.count_publishers(T.POLICY_VISUAL.name) >= 1
                and all(node.count_subscribers(topic) >= n for topic, n in needs.items()) and bool(diag["values"])
                and all(pub.get_subscription_count() >= needs[name] for name, pub in local.items()))

    while not ready():
        _check_alive(supervisor)
        if time.monotonic() > deadline:
            raise TimeoutError(f"graph not ready after {timeout_s:.0f} s (policy_node or twin_merger missing)")
        executor.spin_once(timeout_sec=0.05)
    end = time.monotonic() + 1.0  # discovery is seen on one side first: a moment for the others
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)


def _spin_episode(robot: Any, supervisor: Any, executor: Any, step_timeout_s: float) -> None:
    last_steps, last_change, last_check = -1, time.monotonic(), time.monotonic()
    while not robot.episode["done"]:
        executor.spin_once(timeout_sec=0.05)
        now = time.monotonic()
        if now - last_check > 1.0:  # a node process that died ends the run at once, with its exit code
            _check_alive(supervisor)
            last_check = now
        if robot.episode["steps"] != last_steps:
            last_steps, last_change = robot.episode["steps"], now
        elif now - last_change > step_timeout_s:
            raise TimeoutError(f"no policy command for {step_timeout_s:.0f} s after step {last_steps}")


def _policy_inference_hz(diag: dict[str, Any], executor: Any, wait_s: float = 1.5) -> float | None:
    """predictions / seconds spent predicting, as policy_node measures and reports them on /diagnostics."""
    end = time.monotonic() + wait_s  # its diagnostics period is 0.5 s: take a report from after the last step
    diag["values"] = {}
    while time.monotonic() < end and not diag["values"]:
        executor.spin_once(timeout_sec=0.05)
    value = diag["values"].get("inference_hz")
    return round(float(value), 2) if value not in (None, "none") else None


def compare_paths(task: str, method: str, checkpoint: Path, seed: int, max_steps: int | None = None,
                  threads: int = 1, graph: str = GRAPH, episodes: int = 1) -> dict[str, Any]:
    """Seeded episodes through the graph and through the in-process fast path (closed_loop.evaluate, its
    per-step ``command`` recorded): step counts, the largest command and TCP differences over all steps of all
    episodes, rates of both."""
    import numpy as np

    from vtdp_ros.eval import closed_loop

    started = time.perf_counter()
    figures = evaluate_graph(task, method, checkpoint, episodes, seed, max_steps, threads, graph, trace=True)
    graph_wall_s = time.perf_counter() - started
    traces = figures.pop("episodes_trace")
    trace = {key: [row for t in traces for row in t[key]] for key in ("actions", "tcp_m")}
    recorded: dict[str, list] = {"actions": [], "tcp_m": []}
    original = closed_loop.command

    def recording_command(core: Any, action7: Any) -> Any:
        report = original(core, action7)
        recorded["actions"].append(np.asarray(report.requested, float).tolist())
        recorded["tcp_m"].append(np.asarray(core.world.robot.tcp_pose()[0], float).tolist())
        return report

    closed_loop.command = recording_command  # instrumentation only: restored below
    try:
        started = time.perf_counter()
        inprocess = closed_loop.evaluate(task, method, checkpoint, episodes, seed, max_steps, threads)
        inprocess_wall_s = time.perf_counter() - started
    finally:
        closed_loop.command = original
    same_length = len(trace["actions"]) == len(recorded["actions"])

    def max_diff(key: str) -> float | None:
        return float(np.abs(np.array(trace[key]) - np.array(recorded[key])).max()) if same_length else None

    steps = len(recorded["actions"])
    return {"task": task, "seed": seed, "episodes": episodes, "graph_steps": len(trace["actions"]),
            "graph_episode_steps": figures["episode_steps"], "inprocess_steps": steps,
            "max_action_diff": max_diff("actions"), "max_tcp_diff_m": max_diff("tcp_m"),
            "same_figures": {k: figures[k] == inprocess[k] for k in inprocess if k != "inference_hz"},
            "graph_inference_hz": figures["inference_hz"], "inprocess_inference_hz": inprocess["inference_hz"],
            "graph_steps_per_s": figures["steps_per_s"], "graph_wall_s": round(graph_wall_s, 1),
            "inprocess_steps_per_s": round(steps / inprocess_wall_s, 2), "inprocess_wall_s": round(inprocess_wall_s, 1),
            "graph": figures, "inprocess": inprocess, "trace": {"graph": trace, "inprocess": recorded}}


def main(argv: list[str] | None = None) -> int:
    """``python -m vtdp_ros.eval.graph_eval --task OS --checkpoint X [--seed N --max-steps N]``: compare_paths."""
    import argparse
    import json

    parser = argparse.ArgumentParser(description=compare_paths.__doc__)
    parser.add_argument("--task", required=True)
    parser.add_argument("--method", default="vtdp")
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--max-steps", type=int, default=None)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--graph", default=GRAPH, help="graph config (its twin_merger / sensor / policy parameters)")
    parser.add_argument("--episodes", type=int, default=1)
    args = parser.parse_args(argv)
    out = compare_paths(args.task, args.method, args.checkpoint, args.seed, args.max_steps, args.threads, args.graph,
                        args.episodes)
    for key in ("graph", "inprocess", "trace"):
        out.pop(key)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
