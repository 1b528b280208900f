"""skill_executor_node: executes VASK skill plans in the sim graph with the trained skills (lockstep).

In: the validated plan (``/vtdp/skill_plan``, latched, from vlm_planner_node), the cell's ``reset_done`` events
(task and seed of the scene), and the SIM ONLY privileged state (``/sim/privileged/state``, published by sim_robot
with ``publish_privileged: true``): the skills were trained on privileged object state, which a real cell does
not have, so this node runs on the simulated cell only. Out: the commands (``/servo_node/delta_twist_cmds`` +
``/gripper/command``, stamped with the observation they answer) into sim_robot's command path, which applies
the safety filter (config/safety.yaml); SkillStatus per plan step on ``/vtdp/skill_status``; EpisodeEvent
``start`` / ``end`` (``abort`` when execution raised) on ``/vtdp/episode_events``, so recorder_node records
the episode.

Per plan (a new ``plan_id`` for the task the cell was last reset to): ``start`` (episode id = plan id), then the
cell is reset again to the same task and seed (deterministic: the same scene), so the episode's first
observation is published after ``start`` and lands in the bag; a :class:`~vtdp_ros.graph.privileged.TwinWorld`
rebuilt with that task and seed mirrors the cell, and the unchanged PlanExecutor runs on it: every control step
goes out as a command and the twin takes the privileged state the cell publishes after it. After a failed
step the planner is asked again (a TaskRequest on ``/vask/task_request`` with the failure), at most
``transitions.max_replans`` times (config/executor.yaml); the transition judge is the skills' predicate here.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from msgs_py import geometry, semantic
from msgs_py import topics as T
from msgs_py.errors import MessageFormatError
from msgs_py.stamps import seconds_to_ns
from vtdp_ros.graph import privileged
from vtdp_ros.graph.safety import action_to_twist
from vtdp_ros.nodes.common import declare, publisher, subscription


class CellLost(RuntimeError):
    """The cell did not answer a command within ``step_timeout_s``."""


class StatusObserver:
    """ExecutionObserver that publishes SkillStatus as the in-process datagen recorder writes it."""

    def __init__(self, node: SkillExecutorNode, plan_id: str) -> None:
        self.node, self.plan_id = node, plan_id

    def before_control_step(self, action: np.ndarray) -> None:
        """Nothing: the commands themselves are the record."""

    def _status(self, index: int, skill: str, state: str, message: str = "") -> None:
        status = semantic.SkillStatus(self.plan_id, index, skill, state, message)  # type: ignore[arg-type]
        self.node.status_pub.publish(semantic.encode(status))

    def skill_started(self, index: int, step: Any) -> None:
        self._status(index, step.skill, "running")

    def skill_finished(self, index: int, step: Any, records: list[Any]) -> None:
        import json

        outcomes = [{"skill": r.skill, "outcome": r.outcome, "steps": r.steps} for r in records]
        failed = any(r.outcome != "success" for r in records)
        self._status(index, step.skill, "failed" if failed else "succeeded", json.dumps(outcomes))

    def skill_aborted(self, index: int, step: Any, error: BaseException) -> None:
        self._status(index, step.skill, "aborted", f"{type(error).__name__}: {error}")

    def plan_started(self, plan: Any, replan: int) -> None:
        # no re-publication: vlm_planner published this plan inside the episode's window, so the bag has it once
        self.plan_id = plan.plan_id


class SkillExecutorNode(Node):
    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("skill_executor", **node_kwargs)
        p = declare(self, {"models_dir": "", "executor_config": "", "step_timeout_s": 20.0, "replan": True,
                           "plan_timeout_s": 120.0})
        from sim_bridge import validation as vd
        from vtdp_ros.skills.executor import load_executor_config

        self.step_timeout_s = vd.number(p["step_timeout_s"], "skill_executor: step_timeout_s", gt=0)
        self.plan_timeout_s = vd.number(p["plan_timeout_s"], "skill_executor: plan_timeout_s", gt=0)
        self.replan = vd.boolean(p["replan"], "skill_executor: replan")
        self.models_dir = Path(p["models_dir"]) if p["models_dir"] else None
        if self.models_dir is not None and not self.models_dir.is_dir():
            raise ValueError(f"skill_executor: models_dir {self.models_dir} is not a directory")
        self.executor_config = load_executor_config(Path(p["executor_config"]) if p["executor_config"] else None)
        self.twist_pub = publisher(self, T.TWIST_CMD)
        self.gripper_pub = publisher(self, T.GRIPPER_CMD)
        self.status_pub = publisher(self, T.SKILL_STATUS)
        self.events_pub = publisher(self, T.EPISODE_EVENTS)
        self.request_pub = publisher(self, T.PLAN_REQUEST)
        self.plan_pub = publisher(self, T.SKILL_PLAN)
        self._set_params = self.create_client(SetParameters, f"/{T.SIM_ROBOT_NODE}/set_parameters")
        self._get_params = self.create_client(GetParameters, f"/{T.SIM_ROBOT_NODE}/get_parameters")
        self._reset = self.create_client(T.SIM_RESET.srv_class, T.SIM_RESET.name)
        self._cv = threading.Condition()
        self._state: dict[str, Any] | None = None
        self._states = 0
        self._scene: tuple[str, int] | None = None
        self._plans: deque[semantic.SkillPlan] = deque()
        self._replans: dict[str, semantic.SkillPlan | str] = {}
        self._done: set[str] = set()
        self._closing = False
        self.rejected = 0
        self.scene_wait_s = 5.0  # how long a plan waits for the reset_done of its task (see _run)
        self.scene_query_s = 2.0  # then how long for sim_robot's parameter service (see _scene_from_cell)
        self.twin: privileged.TwinWorld | None = None
        subscription(self, T.PRIVILEGED_STATE, self._on_state)
        subscription(self, T.EPISODE_EVENTS, self._on_event)
        subscription(self, T.SKILL_PLAN, self._on_plan)
        subscription(self, T.PLANNER_STATUS, self._on_planner_status)
        # the merger's newest output stamps: an episode starts and ends once the merged clouds of the cell's
        # current observation are out (in lockstep the merger runs behind the cell), so none of them falls
        # outside the episode's start/end window of the recorder
        self._merged: dict[str, int] = {}
        for spec in (T.POLICY_VISUAL, T.POLICY_TACTILE):
            subscription(self, spec, lambda data, name=spec.name: self._on_merged(name, data), qos="record", raw=True)
        self._worker = threading.Thread(target=self._run, name="skill_executor", daemon=True)
        self._worker.start()
        self.get_logger().info(f"executing plans from {T.SKILL_PLAN.name} on the sim cell (privileged state "
                               f"from {T.PRIVILEGED_STATE.name})")

    # ---- inputs (executor thread) ----
    def _on_state(self, msg: Any) -> None:
        try:
            state = privileged.decode(msg.data)
        except ValueError as error:
            self.rejected += 1
            self.get_logger().warning(f"rejected: {error}")
            return
        with self._cv:
            self._state, self._states = state, self._states + 1
            self._cv.notify_all()

    def _on_event(self, msg: Any) -> None:
        try:
            event = semantic.decode(msg, expected=semantic.EpisodeEvent)
        except MessageFormatError as error:
            self.get_logger().warning(f"rejected episode event: {error}")
            return
        if event.event == "reset_done":
            with self._cv:
                # also while an episode runs: it took its scene at its start (this node's own reset of the
                # cell repeats it), and a reset that comes now is the next plan's
                self._scene = (event.task, int(event.seed))
                self._cv.notify_all()

    def _on_plan(self, msg: Any) -> None:
        try:
            plan = semantic.decode(msg, expected=semantic.SkillPlan)
        except MessageFormatError as error:
            self.get_logger().warning(f"rejected plan: {error}")
            return
        with self._cv:
            if plan.plan_id in self._replans:
                self._replans[plan.plan_id] = plan
            elif plan.plan_id not in self._done and all(q.plan_id != plan.plan_id for q in self._plans):
                self._plans.append(plan)
            self._cv.notify_all()

    def _on_merged(self, name: str, data: bytes) -> None:
        from msgs_py.stamps import header_from_cdr

        with self._cv:
            self._merged[name] = int(header_from_cdr(data)[0])
            self._cv.notify_all()

    def _wait_merged(self, stamp_ns: int, timeout_s: float = 10.0) -> None:
        """Until both merged clouds of the observation stamped ``stamp_ns`` were published (bounded: a warning)."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while not all(self._merged.get(s.name) == stamp_ns for s in (T.POLICY_VISUAL, T.POLICY_TACTILE)):
                left = deadline - time.monotonic()
                if left <= 0 or self._closing:
                    self.get_logger().warning(f"merged clouds of stamp {stamp_ns} not seen within {timeout_s} s "
                                              f"(newest: {self._merged})")
                    return
                self._cv.wait(min(left, 0.2))

    def _on_planner_status(self, msg: Any) -> None:
        try:
            status = semantic.decode(msg, expected=semantic.SkillStatus)
        except MessageFormatError:
            return
        with self._cv:
            if status.state == "failed" and status.plan_id in self._replans:
                self._replans[status.plan_id] = status.message or "planning failed"
                self._cv.notify_all()

    # ---- the worker ----
    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._plans and not self._closing:
                    self._cv.wait(0.5)
                if self._closing:
                    return
                plan = self._plans.popleft()
                # the reset's reset_done event and the plan come on different topics with no order between them:
                # a plan that arrives first waits (bounded) for the reset it was made for
                deadline = time.monotonic() + self.scene_wait_s
                while (self._scene is None or (plan.task and plan.task != self._scene[0])) and not self._closing:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    self._cv.wait(min(left, 0.2))
                scene = self._scene
            if scene is None or (plan.task and plan.task != scene[0]):
                # outside the lock: the service answer arrives on the spinning thread, whose callbacks take it
                cell = self._scene_from_cell()
                if cell is not None and (not plan.task or cell[0] == plan.task):
                    self.get_logger().warning(
                        f"plan {plan.plan_id}: no reset_done for task {plan.task!r} within {self.scene_wait_s} s; "
                        f"sim_robot's parameters say task {cell[0]!r}, seed {cell[1]}")
                    scene = cell
            with self._cv:
                self._done.add(plan.plan_id)  # its re-publication below must not queue it again
            try:
                self._episode(plan, scene)
            except Exception as error:  # noqa: BLE001 - one episode's failure must not end the node
                if not self._closing:
                    self.get_logger().error(f"plan {plan.plan_id}: {type(error).__name__}: {error}")
            finally:
                with self._cv:
                    self._done.add(plan.plan_id)

    def _episode(self, plan: semantic.SkillPlan, scene: tuple[str, int] | None) -> None:
        from vtdp_ros.skills.executor import PlanExecutor

        if scene is None or (plan.task and plan.task != scene[0]):
            reason = (f"plan {plan.plan_id} is for task {plan.task!r} but the cell was reset to "
                      f"{scene[0] if scene else 'no task'}")
            self.get_logger().error(reason)
            self.status_pub.publish(semantic.encode(semantic.SkillStatus(plan.plan_id, -1, "", "failed", reason)))
            return
        task, seed = scene
        episode = plan.plan_id
        with self._cv:
            state = self._state
        if state is not None:  # the scene the plan was made for: its merged clouds are out before the start
            self._wait_merged(seconds_to_ns(float(state["sim_time_s"])))
        self._event(semantic.EpisodeEvent("start", episode, task=task, seed=seed, info={"plan_id": plan.plan_id}))
        # the plan again after start (as the in-process recorder writes it): the latched one from the planner was
        # published before the episode, so the recorder's window would leave it out
        self.plan_pub.publish(semantic.encode(plan))
        try:
            state = self._reset_cell(task, seed)
            if self.twin is None:
                self.twin = privileged.TwinWorld(seed=seed)
            self.twin.reset_like(task, seed, state)
            self.twin.link = self._link
            executor = PlanExecutor(self.twin, self.twin.task, self.executor_config, self.models_dir)
            replanner = self._replanner(plan, task, seed) if self.replan else None
            result = executor.execute(plan, observer=StatusObserver(self, plan.plan_id), replanner=replanner)
        except Exception as error:
            self._event(semantic.EpisodeEvent("abort", episode, task=task, seed=seed,
                                              info={"error": f"{type(error).__name__}: {error}"}))
            raise
        for record in result.records:
            if record.outcome == "not_run":
                self.status_pub.publish(semantic.encode(semantic.SkillStatus(
                    result.plan_ids[record.plan_attempt], record.index, record.skill, "aborted",
                    "not run: an earlier plan step failed")))
        # the last observation's clouds are out already: _link waits for them after every step
        hand = result.hand_forces()
        info = {"failure": result.failure, "control_steps": result.control_steps, "replans": result.replans,
                "plan_ids": result.plan_ids, "step_failure": result.step_failure,
                "protective_stop": result.protective_stop,
                "mean_hand_force_n": hand.mean_hand_force_n if hand.contact_step_means_n else None,
                "max_hand_force_n": hand.max_hand_force_n if hand.contact_step_means_n else None,
                "skills": [s.skill for s in plan.steps]}  # the plan's skills, as the in-process manifest lists
        self._event(semantic.EpisodeEvent("end", episode, task=task, seed=seed, success=bool(result.task_success),
                                          info=info))

    def _event(self, event: semantic.EpisodeEvent) -> None:
        self.events_pub.publish(semantic.encode(event))

    def _wait_future(self, future: Any, what: str, timeout_s: float | None = None) -> Any:
        timeout_s = self.step_timeout_s if timeout_s is None else timeout_s
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout_s):
            raise CellLost(f"{what}: no answer within {timeout_s} s")
        return future.result()

    def _scene_from_cell(self) -> tuple[str, int] | None:
        """The cell's (task, seed) from sim_robot's parameters, or None without an answer.

        reset_done is a volatile event: one published before this node's subscription matched sim_robot's
        publisher (DDS discovery is per pair, slow under load) is never delivered, although the driver saw every
        subscriber (CI: 'reset to no task'). A plan is published after its reset returned, so the parameters
        are that reset's; the episode then resets the cell to them again (_reset_cell)."""
        if self._closing or not self._get_params.wait_for_service(timeout_sec=self.scene_query_s):
            return None
        try:
            answer = self._wait_future(self._get_params.call_async(GetParameters.Request(names=["task", "seed"])),
                                       "get task/seed", self.scene_query_s)
        except CellLost:
            return None
        if answer is None or len(answer.values) != 2:
            return None
        task, seed = answer.values
        return str(task.string_value), int(seed.integer_value)

    def _reset_cell(self, task: str, seed: int) -> dict[str, Any]:
        """The cell reset to (task, seed) again; the privileged state it published after the reset."""
        for client in (self._set_params, self._reset):
            if not client.wait_for_service(timeout_sec=self.step_timeout_s):
                raise CellLost(f"service {client.srv_name} not available")
        values = [Parameter("task", value=task).to_parameter_msg(),
                  Parameter("seed", value=int(seed)).to_parameter_msg()]
        answer = self._wait_future(self._set_params.call_async(SetParameters.Request(parameters=values)),
                                   "set task/seed")
        if not all(r.successful for r in answer.results):
            raise CellLost(f"could not set task/seed on {T.SIM_ROBOT_NODE}")
        with self._cv:
            seen = self._states
        answer = self._wait_future(self._reset.call_async(Trigger.Request()), "reset")
        if not answer.success:
            raise CellLost(f"reset failed: {answer.message}")
        # the first state after the reset request (the task's build settles, so its sim time is not 0)
        return self._next_state(seen, lambda s: s["task"] == task)

    def _next_state(self, seen: int, accept: Any) -> dict[str, Any]:
        deadline = time.monotonic() + self.step_timeout_s
        with self._cv:
            while True:
                if self._states > seen and self._state is not None and accept(self._state):
                    return self._state
                if self._closing:
                    raise CellLost("shutting down")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise CellLost(f"no privileged state from the cell within {self.step_timeout_s} s")
                self._cv.wait(min(left, 0.5))

    def _link(self, action: np.ndarray) -> dict[str, Any]:
        """One control step on the cell: gripper target, then the twist, both stamped with the observation they
        answer (the twin's sim time); returns the state the cell published after that step."""
        twin = self.twin
        assert twin is not None
        stamp = seconds_to_ns(float(twin.sim_time_s))
        target = float(twin.robot.target_gripper_width_m()) + float(action[6])
        control_dt_s = float(twin.control_dt_s)
        tcp_offset_m = float(twin.config.robot.gripper.tcp_offset_from_tool0_m)
        linear, angular = action_to_twist(action[:6], control_dt_s, tcp_offset_m)
        with self._cv:
            seen = self._states
        self.gripper_pub.publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [target], stamp_ns=stamp))
        self.twist_pub.publish(geometry.twist_to_msg(linear, angular, T.TOOL0_FRAME, stamp))
        before = float(twin.sim_time_s)
        state = self._next_state(seen, lambda s: s["sim_time_s"] > before)
        # the merger is part of the lockstep: the next command waits for the policy clouds of this observation,
        # so a merger starved of CPU falls behind by one step at most instead of losing inputs from its queue
        # (the bag then lacked merged clouds at some commanded stamps and `vtdp dataset build` refused it)
        self._wait_merged(seconds_to_ns(float(state["sim_time_s"])))
        return state

    def _replanner(self, first: semantic.SkillPlan, task: str, seed: int) -> Any:
        """Replanning through vlm_planner_node: a TaskRequest with the failure, the new plan by its id."""
        from vtdp_ros.skills.executor import ReplanningFailed

        def replan(request: Any, world: Any) -> semantic.SkillPlan:
            plan_id = f"{first.plan_id}-replan{request.replan}"
            with self._cv:
                self._replans[plan_id] = None  # type: ignore[assignment]
            # the instruction as it was: the node does not know the planner's backend, and the offline ones
            # ground the instruction's clauses rather than read a failure narrative (see executor.transitions)
            self.request_pub.publish(semantic.encode(semantic.TaskRequest(task, seed, first.instruction, plan_id)))
            self.get_logger().warning(f"{request.describe()} Asked the planner for {plan_id}.")
            deadline = time.monotonic() + self.plan_timeout_s
            with self._cv:
                while self._replans.get(plan_id) is None:
                    left = deadline - time.monotonic()
                    if left <= 0 or self._closing:
                        raise ReplanningFailed(f"no plan {plan_id} from the planner within {self.plan_timeout_s} s")
                    self._cv.wait(min(left, 0.5))
                answer = self._replans.pop(plan_id)
                # the plan is on /vtdp/skill_plan (latched): it runs here, inside this episode, and must not
                # queue as an episode of its own when it is delivered again
                self._done.add(plan_id)
            if isinstance(answer, str):
                raise ReplanningFailed(answer)
            return answer

        return replan

    def close(self) -> None:
        with self._cv:
            self._closing = True
            self._cv.notify_all()
        self._worker.join(timeout=5.0)
        if self.twin is not None:
            self.twin.close()
            self.twin = None


def main(argv: list[str] | None = None) -> int:
    from vtdp_ros.nodes.common import run_main

    return run_main(lambda: [SkillExecutorNode()], argv)


if __name__ == "__main__":
    raise SystemExit(main())
