"""``vtdp datagen --via graph``: VASK demonstrations recorded through the lockstep sim graph over DDS.

Processes (config/graphs/sim_datagen.yaml): sim_cell (lockstep, with the SIM ONLY privileged state), twin_merger,
recorder_node (into ``--out``), vlm_planner_node and skill_executor_node. This process is the episode driver:
per episode it resets the cell (task, seed + i) through the sim_robot parameters and ``/sim/reset``, asks
vlm_planner for a plan (a TaskRequest whose ``request_id`` is the episode id, so the plan id is too), and waits
for skill_executor's ``end`` (or ``abort``) event and the recorder's ``recorder_closed`` for that episode. The
finished bag is then judged with the same filter as in-process (config/datagen.yaml; pad contact forces read
back from the bag's contact wrenches at the commanded steps, whole-hand forces from the executor's end event),
placed (kept, or ``rejected/``) and listed in ``<out>/manifest.json``.

``workers`` K > 1 starts K such graphs, each in a ROS domain of its own (vtdp_ros.graph.ros_env.DomainLease:
the graph's processes get it as ROS_DOMAIN_ID, the driver's rclpy context as ``domain_id``), so K lockstep cells
never hear each other. One driver thread per graph takes the next episode from a shared queue; this process
keeps the one manifest (writes under a lock), the folder lock and the figures. An episode depends only on its
seed and plan, so the demos do not depend on K (tests/datagen/test_via_graph.py records two seeds on two graphs
and compares them with the in-process bags).

Differences from the in-process bag, by construction: the recorder keeps ``/vtdp/episode_events`` out of the
bag (it acts on them), and the graph bag holds one more observation per state topic, the one the cell published
after the last command (the state the episode was judged on). The in-process path stays the fast default.
"""

from __future__ import annotations

import json
import os
import queue
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from msgs_py.semantic import SkillPlan
from vtdp_ros.datagen.filtering import Manifest, ManifestEntry, judge, place_bag
from vtdp_ros.datagen.generate import _figures
from vtdp_ros.datagen.recording import DatagenConfig

GRAPH = "config/graphs/sim_datagen.yaml"
PLANNER_NODE = "vlm_planner"  # the ROS node name of vlm_planner_node in that graph
FixedPlan = Callable[[str, int, str], SkillPlan]  # (task, seed, episode id) -> plan; tests: no planner process


def contact_forces_from_bag(bag: Path, threshold_n: float) -> list[float]:
    """Both pads' normal forces (contact wrench force.z) above ``threshold_n`` at the stamps that carry a command:
    the observations the in-process recorder pairs with a command (the same definition of the filter's force)."""
    from rosbags.highlevel import AnyReader

    from msgs_py import topics as T

    pads = [T.pad_topics(side).contact.name for side in T.PAD_SIDES]
    commands: set[int] = set()
    values: list[tuple[int, float]] = []
    with AnyReader([Path(bag)]) as reader:
        for connection, stamp, raw in reader.messages():
            if connection.topic == T.TWIST_CMD.name:
                commands.add(stamp)
            elif connection.topic in pads:
                values.append((stamp, float(reader.deserialize(raw, connection.msgtype).wrench.force.z)))
    return [force for stamp, force in values if stamp in commands and force > threshold_n]


def generate_via_graph(task: str, episodes: int, seed: int, out_dir: Path, config: DatagenConfig, instruction: str,
                       planner: dict[str, Any] | None = None, models_dir: Path | None = None,
                       fixed_plan: FixedPlan | None = None, graph: str = GRAPH,
                       progress: Callable[[Iterable[int]], Iterable[int]] = iter,
                       episode_timeout_s: float = 600.0, executor_config: Path | None = None,
                       replan: bool | None = None, workers: int = 1) -> dict[str, Any]:
    """Record ``episodes`` episodes through the graph; the run's figures (the in-process keys, plus ``via`` and
    ``ros_domain_ids``: the domain of each graph).

    ``planner``: vlm_planner parameters (planner, base_url, model, api_key_env, timeout_s); ``fixed_plan``:
    publish this plan instead (no planner process; for tests and reproductions). ``replan``: the
    skill_executor node's ``replan`` (after a failed step, ask vlm_planner again); None: the graph config's.
    ``workers``: how many graphs record at once, each in a ROS domain of its own (with 1 and ROS_DOMAIN_ID set,
    that domain; otherwise leased ones)."""
    from vtdp_ros.datagen.generate import episode_id
    from vtdp_ros.datagen.lock import FolderLock
    from vtdp_ros.graph.config import load_graph, ros_params_yaml
    from vtdp_ros.graph.ros_env import DomainLease, configure_ros_env

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    workers = min(workers, episodes)  # a graph without an episode would only cost its start-up
    out_dir = Path(out_dir).resolve()
    graph_config = load_graph(graph)
    configure_ros_env(graph_config.ros_env)
    parameters = {node: dict(values) for node, values in graph_config.parameters.items() if node != "launcher"}
    parameters.setdefault("recorder", {})["out_dir"] = str(out_dir)
    parameters.setdefault("sim_robot", {})["publish_privileged"] = True
    if config.policy_rgb_size_px:  # the RGB policies' image, recorded every step as in-process
        parameters.setdefault("sim_depth_camera", {})["policy_rgb_size_px"] = int(config.policy_rgb_size_px)
        topics = list(parameters["recorder"].get("topics", []))
        parameters["recorder"]["topics"] = [*topics, "policy_rgb"] if "policy_rgb" not in topics else topics
    parameters.setdefault("skill_executor", {})["models_dir"] = str(Path(models_dir).resolve()) if models_dir else ""
    if executor_config is not None:
        parameters["skill_executor"]["executor_config"] = str(Path(executor_config).resolve())
    parameters.setdefault("vlm_planner", {}).update({k: v for k, v in (planner or {}).items() if v is not None})
    skip = {"vlm_planner"} if fixed_plan is not None else set()
    if replan is not None:
        parameters["skill_executor"]["replan"] = bool(replan)
    if fixed_plan is not None:  # no planner to ask again: a failed step ends the episode, as in-process
        parameters["skill_executor"]["replan"] = False
    started = time.perf_counter()
    entries: list[ManifestEntry] = []
    leases: list[Any] = []
    graphs: list[_Graph] = []
    threads: list[threading.Thread] = []
    stop = threading.Event()
    try:
        if workers == 1 and "ROS_DOMAIN_ID" in os.environ:
            domain_ids = [int(os.environ["ROS_DOMAIN_ID"])]
        else:
            leases = [DomainLease() for _ in range(workers)]
            domain_ids = [lease.domain_id for lease in leases]
        with (FolderLock(out_dir, "vtdp datagen --via graph"),
              tempfile.TemporaryDirectory(prefix="vtdp_datagen_") as tmp):
            manifest = _LockedManifest(Manifest(out_dir, {
                "max_mean_contact_force_n": config.max_mean_contact_force_n,
                "max_peak_contact_force_n": config.max_peak_contact_force_n,
                "contact_threshold_n": config.contact_threshold_n}))
            ids = [episode_id(task, seed + i) for i in range(episodes)]
            for eid in ids:
                for path in (out_dir / eid, out_dir / "rejected" / eid):
                    if path.exists():
                        raise FileExistsError(f"episode bag exists already: {path} (choose another --out or --seed)")
            params_file = Path(tmp) / "params.yaml"
            params_file.write_text(ros_params_yaml(parameters))
            try:
                for domain_id in domain_ids:  # start every graph first: their start-ups overlap
                    graphs.append(_Graph(graph_config, params_file, skip, domain_id, fixed_plan is None, stop))
                for one in graphs:
                    one.driver.wait_ready()
                todo: queue.SimpleQueue[int] = queue.SimpleQueue()
                for i in range(episodes):
                    todo.put(i)
                done: queue.SimpleQueue[ManifestEntry | BaseException] = queue.SimpleQueue()

                def work(driver: _Driver) -> None:
                    while not stop.is_set():
                        try:
                            i = todo.get_nowait()
                        except queue.Empty:
                            return
                        try:
                            driver.episodes += 1
                            done.put(driver.episode(task, seed + i, ids[i], instruction, fixed_plan, out_dir, config,
                                                    manifest, episode_timeout_s))
                        except BaseException as error:  # noqa: BLE001 - handed to the main thread, raised there
                            done.put(error)
                            return

                threads += [threading.Thread(target=work, args=(one.driver,), name=f"datagen-graph-{one.domain_id}",
                                             daemon=True) for one in graphs]
                for thread in threads:
                    thread.start()
                for _ in progress(range(episodes)):
                    item = _next_done(done, threads)
                    if isinstance(item, BaseException):
                        raise item
                    entries.append(item)
            finally:
                stop.set()
                for thread in threads:  # each sees the stop within one spin (50 ms) and leaves its node alone
                    thread.join(timeout=10.0)
                for one in graphs:
                    one.close(graph_config.shutdown_grace_s)
    finally:
        for lease in leases:
            lease.release()
    seconds = time.perf_counter() - started
    figures = _figures(task, episodes, entries, out_dir)   # the in-process run's keys, computed once
    kept = figures["kept"]
    return {**figures,
            "seconds_per_episode": round(seconds / episodes, 2),
            "kept_per_hour": round(kept / seconds * 3600, 1) if seconds > 0 else None, "via": "graph",
            "workers": len(domain_ids), "ros_domain_ids": domain_ids,
            "episodes_per_graph": [one.driver.episodes for one in graphs if one.driver is not None],
            "resumed_finished": 0,
            "wall_s": round(seconds, 1)}


def _next_done(done: queue.SimpleQueue, threads: list[threading.Thread]) -> Any:
    """The next finished episode (or a driver thread's error); an error if every driver ended without one."""
    while True:
        try:
            return done.get(timeout=0.5)
        except queue.Empty:
            if not any(thread.is_alive() for thread in threads):
                try:
                    return done.get_nowait()
                except queue.Empty:
                    return RuntimeError("datagen --via graph: every driver thread ended before the episodes did")


class _LockedManifest:
    """The run's one manifest, written by the driver threads one entry at a time."""

    def __init__(self, manifest: Manifest) -> None:
        self._manifest, self._lock = manifest, threading.Lock()

    def add(self, entry: ManifestEntry) -> None:
        with self._lock:
            self._manifest.add(entry)


class _Graph:
    """One lockstep sim graph in its own ROS domain and its episode driver."""

    def __init__(self, graph_config: Any, params_file: Path, skip: set[str], domain_id: int, with_planner: bool,
                 stop: threading.Event) -> None:
        from vtdp_ros.graph.supervisor import Supervisor

        self.domain_id = domain_id
        self.supervisor = Supervisor({**os.environ, "ROS_DOMAIN_ID": str(domain_id)})
        self.driver: _Driver | None = None
        try:
            for process in graph_config.processes:
                if process.name not in skip:
                    self.supervisor.start(process, params_file)
            self.driver = _Driver(self.supervisor, with_planner, domain_id, stop)
        except BaseException:
            self.supervisor.shutdown(graph_config.shutdown_grace_s)
            raise

    def close(self, grace_s: float) -> None:
        try:
            if self.driver is not None:
                self.driver.close()
        finally:
            self.supervisor.shutdown(grace_s)


class _Driver:
    """The episode driver's rclpy node: resets, plan requests (or fixed plans), episode events."""

    def __init__(self, supervisor: Any, with_planner: bool, domain_id: int, stop: threading.Event) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        from msgs_py import topics as T
        from sim_bridge.config import load_cell_config
        from vtdp_ros.nodes.cell_client import CellClient
        from vtdp_ros.nodes.common import publisher, subscription

        self.supervisor, self.with_planner, self.stop = supervisor, with_planner, stop
        self.episodes = 0  # episodes this graph started
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        # one name per graph: two drivers in one process share the rosout logger by node name
        self.node = Node(f"datagen_driver_d{domain_id}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        cell = load_cell_config()
        control_dt_s = 1.0 / cell.robot.control.control_hz
        self.client = CellClient(self.node, self.executor, control_dt_s, cell.robot.gripper.tcp_offset_from_tool0_m)
        self.events: list[Any] = []
        self.planner_failures: dict[str, str] = {}
        self.plan_pub = publisher(self.node, T.SKILL_PLAN)
        self.request_pub = publisher(self.node, T.PLAN_REQUEST)
        subscription(self.node, T.EPISODE_EVENTS, self._on_event)
        subscription(self.node, T.PLANNER_STATUS, self._on_planner_status)
        # the executor refuses a plan before its start (step -1 'failed', e.g. a plan for another task): the
        # episode ends there, as a planner failure does, instead of running into the episode timeout
        subscription(self.node, T.SKILL_STATUS, self._on_skill_status)
        self.T = T

    def _on_event(self, msg: Any) -> None:
        from msgs_py import semantic

        try:
            self.events.append(semantic.decode(msg, expected=semantic.EpisodeEvent))
        except ValueError:
            pass

    def _on_planner_status(self, msg: Any) -> None:
        from msgs_py import semantic

        try:
            status = semantic.decode(msg, expected=semantic.SkillStatus)
        except ValueError:
            return
        if status.state == "failed":
            self.planner_failures[status.plan_id] = status.message

    def _on_skill_status(self, msg: Any) -> None:
        from msgs_py import semantic

        try:
            status = semantic.decode(msg, expected=semantic.SkillStatus)
        except ValueError:
            return
        if status.state == "failed" and status.step_index == -1 and not status.skill:
            self.planner_failures.setdefault(status.plan_id, f"executor refused the plan: {status.message}")

    def _check_alive(self) -> None:
        dead = [c for c in self.supervisor.children if c.proc.poll() is not None]
        if dead:
            raise RuntimeError("graph process died: " + ", ".join(f"{c.config.name} (exit {c.proc.returncode})"
                                                                  for c in dead))

    def spin_until(self, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = last_check = time.monotonic()
        deadline += timeout_s
        while not condition():
            if self.stop.is_set():
                raise RuntimeError("datagen --via graph: stopped (another graph failed or the run was interrupted)")
            now = time.monotonic()
            if now - last_check > 1.0:
                self._check_alive()
                last_check = now
            if now > deadline:
                raise TimeoutError(f"datagen --via graph: {what} within {timeout_s:.0f} s")
            self.executor.spin_once(timeout_sec=0.05)

    def _planner_sees_the_camera(self) -> bool:
        """The planner subscribes to the colour image. In lockstep the cell publishes one frame at a reset and
        none until something moves, so a planner whose subscription is discovered after the first reset's frame
        waited its whole image_timeout_s and planned nothing (the first episode of a run, under load)."""
        infos = self.node.get_subscriptions_info_by_topic(self.T.CAMERA_COLOR.name)
        return any(info.node_name == PLANNER_NODE for info in infos)

    def wait_ready(self, timeout_s: float = 180.0) -> None:
        """Until the recorder and the executor listen to episode events, the executor to plans and privileged
        state, the merger to the camera, the recorder and the executor to the merger, and (with one) the planner
        to requests."""
        T, node = self.T, self.node

        def ready() -> bool:
            return (node.count_subscribers(T.EPISODE_EVENTS.name) >= 3  # recorder, executor, us
                    and node.count_subscribers(T.SKILL_PLAN.name) >= 2  # executor, recorder
                    and node.count_subscribers(T.PRIVILEGED_STATE.name) >= 1
                    and node.count_subscribers(T.CAMERA_POINTS.name) >= 1
                    # the recorder and the executor (it steps in lockstep with the merger's clouds)
                    and node.count_subscribers(T.POLICY_VISUAL.name) >= 2
                    and node.count_subscribers(T.POLICY_TACTILE.name) >= 2
                    and node.count_publishers(T.POLICY_TACTILE.name) >= 1
                    and node.count_publishers(T.TWIST_CMD.name) >= 2  # executor, our CellClient
                    and (not self.with_planner or (node.count_subscribers(T.PLAN_REQUEST.name) >= 1
                                                   and self._planner_sees_the_camera())))

        self.spin_until(ready, timeout_s, "the graph was not ready (recorder, merger, executor, planner)")
        end = time.monotonic() + 1.0  # discovery is seen on one side first: a moment for the others
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def episode(self, task: str, seed: int, eid: str, instruction: str, fixed_plan: FixedPlan | None, out_dir: Path,
                config: DatagenConfig, manifest: Manifest, timeout_s: float) -> ManifestEntry:
        from msgs_py import semantic

        started = time.perf_counter()
        self.events.clear()
        self.client.reset(task, seed)
        if fixed_plan is not None:
            self.plan_pub.publish(semantic.encode(fixed_plan(task, seed, eid)))
        else:
            self.request_pub.publish(semantic.encode(semantic.TaskRequest(task, seed, instruction, eid)))

        def find(kind: str) -> Any:
            return next((e for e in self.events if e.event == kind and e.episode_id == eid), None)

        def finished() -> bool:
            return eid in self.planner_failures or find("recorder_closed") is not None

        self.spin_until(finished, timeout_s, f"episode {eid} did not finish")
        if eid in self.planner_failures and find("start") is None:
            entry = ManifestEntry(eid, task, seed, None, False, judge(False, None, None, 0, 0, planned=False), False,
                                  None, 0, None, None, [], failure=self.planner_failures[eid],
                                  seconds=time.perf_counter() - started)
            manifest.add(entry)
            return entry
        closed = find("recorder_closed")
        self.spin_until(lambda: find("end") is not None or find("abort") is not None, 10.0,
                        f"no end event for {eid}")
        end = find("end")
        info = end.info if end is not None else {}
        error = None if end is not None else str((find("abort").info or {}).get("error", "aborted"))
        bag = Path(closed.info["path"])
        counts = closed.info.get("counts", {})
        forces = contact_forces_from_bag(bag, config.contact_threshold_n) if closed.info.get("finished") else []
        mean = float(np.mean(forces)) if forces else None
        peak = float(np.max(forces)) if forces else None
        success = bool(end.success) if end is not None else False
        reason = judge(success, mean, peak, config.max_mean_contact_force_n, config.max_peak_contact_force_n, error,
                       hand_mean_n=info.get("mean_hand_force_n"), hand_peak_n=info.get("max_hand_force_n"),
                       max_hand_mean_n=config.max_mean_hand_force_n, max_hand_peak_n=config.max_peak_hand_force_n)
        path = place_bag(out_dir, bag, reason is None) if closed.info.get("finished") else bag
        entry = ManifestEntry(
            eid, task, seed, str(path.relative_to(out_dir)), reason is None, reason, success,
            info.get("control_steps"), int(counts.get(self.T.TWIST_CMD.name, 0)), mean, peak,
            list(info.get("skills", [])), failure=error or info.get("failure"), seconds=time.perf_counter() - started,
            mean_hand_force_n=info.get("mean_hand_force_n"), peak_hand_force_n=info.get("max_hand_force_n"),
            protective_stop=info.get("protective_stop") is not None, replans=int(info.get("replans") or 0))
        manifest.add(entry)
        return entry

    def close(self) -> None:
        import rclpy

        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)


def main(argv: list[str] | None = None) -> int:
    """``python -m vtdp_ros.datagen.graph --task OS --out DIR``: one episode through the graph (debugging)."""
    import argparse

    from vtdp_ros.datagen.recording import load_datagen_config
    from vtdp_ros.planner.service import task_instruction

    parser = argparse.ArgumentParser(description=generate_via_graph.__doc__)
    parser.add_argument("--task", required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=1)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--planner", default="grounded")
    args = parser.parse_args(argv)
    figures = generate_via_graph(args.task, args.episodes, args.seed, args.out, load_datagen_config(),
                                 task_instruction(args.task, ""), {"planner": args.planner})
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
