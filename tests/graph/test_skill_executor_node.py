"""skill_executor_node's parts: the SIM ONLY privileged state, the twin world the skills run on, the node's
parameters. The node over DDS, end to end, is tests/datagen/test_via_graph.py (its bag equals the in-process one).
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from msgs_py.semantic import SkillPlan, SkillStep
from sim_bridge.world import SimWorld
from vtdp_ros.graph.privileged import TwinWorld, decode, encode, privileged_state
from vtdp_ros.skills.executor import ExecutionObserver, PlanExecutor

REPO = Path(__file__).resolve().parents[2]
PLAN = SkillPlan("p", "grasp the block", [SkillStep("grasp", {"target_object": "block"})], task="OS")


class Trace(ExecutionObserver):
    def __init__(self, world: SimWorld) -> None:
        self.world, self.rows = world, []

    def before_control_step(self, action: np.ndarray) -> None:
        self.rows.append(np.concatenate([action, self.world.robot.tcp_matrix()[:3, 3]]))


def test_the_twin_runs_the_executor_exactly_as_the_cell_would():
    """The executor on a twin that steps a separate cell through a link (the node's set-up without DDS) gives
    the same commands, TCP path and outcome as the executor on the cell itself; the cell is reset twice first
    (as in the graph), which reuses body ids in another order."""
    reference = SimWorld(seed=3)
    reference.reset(task="OS", seed=3)
    expected = Trace(reference)
    direct = PlanExecutor(reference).execute(PLAN, observer=expected)
    reference.close()
    cell, twin = SimWorld(seed=0), TwinWorld(seed=3)
    try:
        cell.reset(task="OS", seed=3)
        cell.reset(task="OS", seed=3)
        twin.reset_like("OS", 3, decode(encode(privileged_state(cell))))

        def link(action: np.ndarray) -> dict:
            cell.step(action)
            return decode(encode(privileged_state(cell)))  # through JSON, as on the topic

        twin.link = link
        seen = Trace(twin)
        mirrored = PlanExecutor(twin).execute(PLAN, observer=seen)
    finally:
        cell.close()
        twin.close()
    assert len(seen.rows) == len(expected.rows) > 30
    assert np.array_equal(np.array(seen.rows), np.array(expected.rows))
    assert [(r.skill, r.outcome, r.steps) for r in mirrored.records] == [
        (r.skill, r.outcome, r.steps) for r in direct.records]
    assert (mirrored.task_success, mirrored.control_steps) == (direct.task_success, direct.control_steps)


def test_the_twin_refuses_another_scene():
    cell, twin = SimWorld(seed=0), TwinWorld(seed=0)
    try:
        cell.reset(task="OS", seed=1)
        twin.reset_like("OS", 1, privileged_state(cell))
        with pytest.raises(RuntimeError, match="without a link"):
            twin.step(np.zeros(7))
        cell.reset(task="CP", seed=1)  # the cell moved on to another scene: the twin does not take its state
        with pytest.raises(ValueError, match="do not match the twin"):
            twin.sync(privileged_state(cell))
    finally:
        cell.close()
        twin.close()


@pytest.mark.parametrize(("text", "problem"), [
    ("not json", "not JSON"), ("[1, 2]", "kind"), ('{"kind": "other"}', "kind"),
    (json.dumps({"kind": "sim_privileged_state", "bodies": {}}), "missing 'sim_time_s'"),
    ('{"kind": "sim_privileged_state", "sim_time_s": NaN}', "non-finite number NaN"),
    ('{"kind": "sim_privileged_state", "sim_time_s": 1e999}', "non-finite number 1e999")])
def test_a_bad_privileged_message_is_a_clear_error(text, problem):
    with pytest.raises(ValueError, match=problem):
        decode(text)


@pytest.mark.parametrize(("param", "named"), [("step_timeout_s:=-1.0", "step_timeout_s"),
                                               ("models_dir:=/nonexistent/models", "models_dir")])
def test_a_bad_parameter_is_one_error_line_and_exit_2(param: str, named: str, ros_domain: int):
    proc = subprocess.run([sys.executable, "-m", "vtdp_ros.nodes.skill_executor_node", "--ros-args", "-p", param],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    lines = [line for line in proc.stderr.splitlines() if line.strip() and "pybullet build time" not in line]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and named in lines[0] and "Traceback" not in proc.stderr


def _record_episodes(node) -> tuple[list[tuple[str, object]], threading.Event]:  # noqa: ANN001
    """Replaces the node's episode runner (the cell is not up in these tests): records (plan id, scene) of each
    plan the worker would run and sets the event."""
    ran: list[tuple[str, object]] = []
    done = threading.Event()

    def episode(plan, scene) -> None:  # noqa: ANN001
        ran.append((plan.plan_id, scene))
        done.set()

    node._episode = episode
    return ran, done


def test_a_plan_that_arrives_before_its_reset_done_waits_for_it(ros_domain: int):
    """The plan (/vtdp/skill_plan) and the reset's reset_done (/vtdp/episode_events) have no order between them:
    a plan that comes first runs on the scene of the reset that follows it; one whose reset never comes is refused
    once the bounded wait is over (seen in CI: a plan refused as 'reset to no task', the episode then timed out)."""
    import time

    import rclpy

    from msgs_py import semantic
    from vtdp_ros.nodes.skill_executor_node import SkillExecutorNode

    context = rclpy.Context()
    rclpy.init(context=context)
    node = SkillExecutorNode(context=context)
    ran, done = _record_episodes(node)
    node.scene_wait_s = 3.0
    try:
        node._on_plan(semantic.encode(SkillPlan("early", "grasp the block", PLAN.steps, task="OS")))
        time.sleep(0.5)
        assert ran == []  # still waiting for its reset
        node._on_event(semantic.encode(semantic.EpisodeEvent("reset_done", "", task="OS", seed=7)))
        assert done.wait(5.0)
        assert ran == [("early", ("OS", 7))]
        done.clear()
        started = time.monotonic()
        node._on_plan(semantic.encode(SkillPlan("other", "open the cabinet", PLAN.steps, task="CP")))
        assert done.wait(10.0)
        assert ran[-1] == ("other", ("OS", 7))  # handed on to _episode, which refuses a plan for another task
        assert time.monotonic() - started >= 2.5
    finally:
        node.close()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_a_lost_reset_done_is_recovered_from_sim_robots_parameters(ros_domain: int):
    """reset_done is volatile: published before the executor's subscription matched sim_robot's publisher, it is
    never delivered (CI under load: the plan was refused as 'reset to no task' and the episode had no bag). After
    the bounded wait the executor asks sim_robot's parameter service for the scene; with no answer it refuses."""

    import rclpy
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.node import Node

    from msgs_py import semantic
    from msgs_py import topics as T
    from vtdp_ros.nodes.skill_executor_node import SkillExecutorNode

    context = rclpy.Context()
    rclpy.init(context=context)
    node = SkillExecutorNode(context=context)
    cell = Node(T.SIM_ROBOT_NODE, context=context)  # stands in for sim_robot's parameters only
    cell.declare_parameter("task", "OS")
    cell.declare_parameter("seed", 11)
    executor = MultiThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(cell)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    ran, done = _record_episodes(node)
    node.scene_wait_s = 1.0
    try:
        node._on_plan(semantic.encode(SkillPlan("lost", "grasp the block", PLAN.steps, task="OS")))
        assert done.wait(20.0)
        assert ran == [("lost", ("OS", 11))]
        done.clear()
        # a plan for another task than the cell's: the parameters do not make it runnable
        node._on_plan(semantic.encode(SkillPlan("other", "open the cabinet", PLAN.steps, task="CP")))
        assert done.wait(20.0)
        assert ran[-1] == ("other", None)
    finally:
        executor.shutdown()
        node.close()
        node.destroy_node()
        cell.destroy_node()
        rclpy.try_shutdown(context=context)
