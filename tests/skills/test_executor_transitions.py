"""Transitions (item 4 of VASK v2): time-outs from config/executor.yaml, the transition judge, bounded replanning.

The failing skill is a fake (a wrapper around ``PlanExecutor._run_step`` that reports a time-out without moving),
so these tests do not depend on how well the committed checkpoints do; the planner is the loopback keyword
fixture over real HTTP (and a scripted loopback server for the VLM judge).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from msgs_py.semantic import SkillPlan, SkillStep
from sim_bridge.config import ConfigError
from sim_bridge.world import SimWorld
from vtdp_ros.planner.knowledge_base import load_vask_config
from vtdp_ros.planner.loopback_vlm import LoopbackVLMServer, ScriptedResponder, http_error_reply
from vtdp_ros.planner.vlm_client import ChatCompletionsClient
from vtdp_ros.skills.executor import (
    ExecutionObserver,
    PlanExecutor,
    ReplanningFailed,
    StepRecord,
    TransitionConfig,
    VLMTransitionJudge,
    load_executor_config,
    planner_replanner,
    summarize,
)
from vtdp_ros.skills.executor.transitions import parse_yes_no
from vtdp_ros.skills.library import load_skill_library

OS_PLAN = [SkillStep("grasp", {"target_object": "block"}), SkillStep("move", {"target_object": "platform"}),
           SkillStep("open", {})]


@pytest.fixture()
def os_world():
    world = SimWorld(seed=0)
    world.reset(task="OS", seed=0)
    yield world
    world.close()


def _executor(world: SimWorld, max_replans: int = 1, **timeouts: int) -> PlanExecutor:
    config = load_executor_config()
    return PlanExecutor(world, world.task, dataclasses.replace(
        config, settle_steps=0, transitions=TransitionConfig(dict(timeouts), False, max_replans)))


def _fake_skills(executor: PlanExecutor, fail_first: int) -> list[str]:
    """The first ``fail_first`` grasps report a time-out, every other step succeeds; nothing moves."""
    calls: list[str] = []

    def run_step(index, step, meter):  # noqa: ANN001, ANN202
        calls.append(step.skill)
        failing = step.skill == "grasp" and calls.count("grasp") <= fail_first
        return [StepRecord(index, step.skill, "learned (SAC)", "timeout" if failing else "success", 0)]

    executor._run_step = run_step  # type: ignore[method-assign]
    return calls


def _keyword_replanner(server: LoopbackVLMServer):  # noqa: ANN202
    config = load_vask_config()
    client = ChatCompletionsClient(server.base_url, server.model)
    return planner_replanner("Grasp the block and stack it onto the platform", client, load_skill_library(),
                             config, "OS", lambda world: world.capture_camera().rgb, tell_failure=False)


class PlanLog(ExecutionObserver):
    def __init__(self) -> None:
        self.plans: list[tuple[str, int]] = []

    def plan_started(self, plan, replan):  # noqa: ANN001, ANN201
        self.plans.append((plan.plan_id, replan))


def test_a_failed_skill_is_replanned_with_the_keyword_planner_and_execution_continues(os_world):
    executor = _executor(os_world, max_replans=1)
    calls = _fake_skills(executor, fail_first=1)
    log = PlanLog()
    with LoopbackVLMServer() as server:
        result = executor.execute(SkillPlan("p0", "stack", OS_PLAN, task="OS"), observer=log,
                                  replanner=_keyword_replanner(server))
        requests = len(server.requests)
    assert requests == 1  # the planner was asked once more, after the failed grasp
    assert calls == ["grasp", "grasp", "move", "open"]  # the new plan (grasp, move, open) ran to its end
    assert result.replans == 1 and result.plan_ids == ["p0", "p0-replan1"] and log.plans == [("p0-replan1", 1)]
    assert [(r.skill, r.outcome, r.plan_attempt) for r in result.records] == [
        ("grasp", "timeout", 0), ("move", "not_run", 0), ("open", "not_run", 0),
        ("grasp", "success", 1), ("move", "success", 1), ("open", "success", 1)]
    assert result.step_failure is None  # the last plan ran through; the scene (nothing moved) decides
    assert result.task_success is False and result.failure == "task_predicate_false"
    figures = summarize("OS", [{"planned": True, "result": result, "failure": result.failure}])
    assert figures["replans"] == 1 and result.to_dict()["replans"] == 1


def test_replanning_is_bounded_by_max_replans(os_world):
    executor = _executor(os_world, max_replans=2)
    calls = _fake_skills(executor, fail_first=10)
    asked: list[tuple[str, str, int]] = []

    def replanner(request, world):  # noqa: ANN001, ANN202
        asked.append((request.skill, request.reason, request.replan))
        assert "grasp" in request.describe() and "timeout" in request.describe()
        return SkillPlan(f"r{request.replan}", "stack", OS_PLAN, task="OS")

    result = executor.execute(SkillPlan("p0", "stack", OS_PLAN, task="OS"), replanner=replanner)
    assert asked == [("grasp", "timeout", 1), ("grasp", "timeout", 2)]
    assert calls == ["grasp"] * 3 and result.replans == 2
    assert result.failure == "grasp:timeout" and result.step_failure == "grasp:timeout"


def test_no_replanning_without_a_replanner_or_with_max_replans_zero(os_world):
    for executor, replanner in ((_executor(os_world, max_replans=0), lambda r, w: pytest.fail("asked")),
                                (_executor(os_world, max_replans=3), None)):
        calls = _fake_skills(executor, fail_first=1)
        result = executor.execute(SkillPlan("p0", "stack", OS_PLAN, task="OS"), replanner=replanner)
        assert calls == ["grasp"] and result.replans == 0 and result.failure == "grasp:timeout"


def test_a_replanner_without_a_plan_ends_the_episode_with_the_original_failure(os_world):
    executor = _executor(os_world, max_replans=2)
    _fake_skills(executor, fail_first=1)

    def replanner(request, world):  # noqa: ANN001, ANN202
        raise ReplanningFailed("no valid plan after 3 attempt(s)")

    result = executor.execute(SkillPlan("p0", "stack", OS_PLAN, task="OS"), replanner=replanner)
    assert result.replans == 0 and result.failure == "grasp:timeout"
    assert result.replan_errors == ["replan 1: no valid plan after 3 attempt(s)"]


def test_a_learned_skill_ends_at_its_configured_time_out(os_world):
    executor = _executor(os_world, grasp=3)
    executor.config = dataclasses.replace(executor.config, approach={**executor.config.approach, "enabled": False})
    result = executor.execute(SkillPlan("p0", "stack", OS_PLAN[:1], task="OS"))
    (grasp,) = result.records
    assert (grasp.skill, grasp.steps, grasp.outcome, grasp.judged_by) == ("grasp", 3, "timeout", "predicate")


@pytest.mark.parametrize(("answer", "verdict"), [
    ("yes", True), ("No.", False), ("<think>it is not no</think>Yes, it is done", True),
    ('{"done": false}', False), ("maybe", None), ("yes or no", None), ("", None)])
def test_parse_yes_no(answer, verdict):
    assert parse_yes_no(answer) is verdict


def test_the_vlm_judge_asks_with_the_image_and_retries(os_world):
    from vtdp_ros.skills.executor.transitions import PredicateJudge

    step = OS_PLAN[0]
    assert PredicateJudge().judge(step, True, os_world).success is True
    script = ScriptedResponder(["I cannot tell", "no", http_error_reply(429, retry_after="0"), "yes"])
    with LoopbackVLMServer(script) as server:
        client = ChatCompletionsClient(server.base_url, server.model, max_retries=2, retry_backoff_s=0.01)
        judge = VLMTransitionJudge(client, lambda world: world.capture_camera().rgb)
        first = judge.judge(step, True, os_world)    # unclear, then "no": overrules the predicate
        second = judge.judge(step, False, os_world)  # a 429 retried by the client, then "yes"
    assert (first.success, first.judged_by, first.predicate) == (False, "vlm", True)
    assert (second.success, second.judged_by) == (True, "vlm")
    assert judge.stats == {"judge_unclear_answers": 1, "judge_answers": 2}
    content = script.requests[0][0]["content"]
    assert any(part.get("type") == "image_url" and part["image_url"]["url"].startswith("data:image/png;base64,")
               for part in content)
    assert "grasp" in content[0]["text"]


def test_an_unreachable_judge_leaves_the_predicate_standing(os_world):
    client = ChatCompletionsClient("http://127.0.0.1:9/v1", "none", max_retries=0)
    verdict = VLMTransitionJudge(client, lambda world: world.capture_camera().rgb).judge(OS_PLAN[0], True, os_world)
    assert (verdict.success, verdict.judged_by) == (True, "predicate") and "failed" in verdict.detail


def test_the_judge_overrules_a_skill_outcome_in_the_execution(os_world):
    executor = _executor(os_world)
    _fake_skills(executor, fail_first=0)

    class No:
        def judge(self, step, predicate_success, world):  # noqa: ANN001, ANN201
            from vtdp_ros.skills.executor import Verdict

            return Verdict(False, "vlm", predicate_success)

    result = executor.execute(SkillPlan("p0", "stack", OS_PLAN, task="OS"), judge=No())
    assert [(r.skill, r.outcome, r.judged_by) for r in result.records][:2] == [
        ("grasp", "judge_rejected", "vlm"), ("move", "not_run", None)]


@pytest.mark.parametrize(("text", "where"), [
    ("transitions: {max_replans: -1}", "transitions.max_replans"),
    ("transitions: {vlm_judge: 'false'}", "transitions.vlm_judge"),
    ("transitions: {timeout_steps: {grasp: 0}}", "transitions.timeout_steps.grasp"),
    ("transitions: {timeout_steps: {open: 10}}", "transitions.timeout_steps.open"),
    ("transitions: {max_replan: 1}", "max_replan"),
])
def test_bad_transition_config_is_one_clear_error(tmp_path: Path, text, where):
    from sim_bridge.config import config_dir

    base = (config_dir() / "executor.yaml").read_text()
    base = base[:base.index("\ntransitions:")]
    path = tmp_path / "executor.yaml"
    path.write_text(base + "\n" + text + "\n")
    with pytest.raises(ConfigError, match=where.replace(".", r"\.")):
        load_executor_config(path)


@pytest.mark.parametrize(("text", "where"), [
    ("pour_dwell: {steps: -1, min_tilt_rad: 1.2}", "pour_dwell.steps"),
    ("pour_dwell: {steps: 30, min_tilt_rad: 4.0}", "pour_dwell.min_tilt_rad"),
    ("pour_dwell: {step: 30, min_tilt_rad: 1.2}", "step"),
])
def test_bad_pour_dwell_config_is_one_clear_error(tmp_path: Path, text, where):
    import re

    from sim_bridge.config import config_dir

    base = re.sub(r"\npour_dwell:.*\n", "\n", (config_dir() / "executor.yaml").read_text())
    path = tmp_path / "executor.yaml"
    path.write_text(base + "\n" + text + "\n")
    with pytest.raises(ConfigError, match=where.replace(".", r"\.")):
        load_executor_config(path)


def test_a_rotate_that_tilts_past_the_pour_threshold_is_followed_by_a_still_dwell():
    from vtdp_ros.skills.executor.metering import StepMeter

    world = SimWorld(seed=0)
    try:
        world.reset(task="PB", seed=0)
        config = dataclasses.replace(load_executor_config(), pour_dwell_steps=12, pour_dwell_min_tilt_rad=1.2)
        executor = PlanExecutor(world, world.task, config)
        meter = StepMeter(world, 0.05)
        rotate = StepRecord(2, "rotate", "learned (SAC)", "success", 10)
        assert executor._pour_dwell(2, rotate, meter) == []          # top-down grip: nothing to pour
        for _ in range(30):                                          # 1.5 rad about the pinch axis
            world.step(np.array([0, 0, 0, 0, 0.05, 0, 0]))
        meter.take()
        assert executor.tool_tilt_rad() > 1.2
        tcp_before = world.robot.tcp_matrix()
        failed = StepRecord(2, "rotate", "learned (SAC)", "dropped", 10)
        assert executor._pour_dwell(2, failed, meter) == []          # only after a successful turn
        [dwell] = executor._pour_dwell(2, rotate, meter)
        assert (dwell.skill, dwell.kind, dwell.outcome, dwell.steps) == ("dwell[hold]", "primitive", "success", 12)
        assert np.allclose(world.robot.tcp_matrix(), tcp_before, atol=5e-3)   # held still (the arm settles ~2 mrad)
        meter.close()
    finally:
        world.close()


def test_the_transition_judge_sees_the_rotate_before_its_dwell():
    class Judge:
        def judge(self, step, predicate_success, world):  # noqa: ANN001, ANN201
            return dataclasses.make_dataclass("Verdict", ["success", "judged_by"])(False, "vlm")

    executor = PlanExecutor.__new__(PlanExecutor)   # _judge needs only the records, the judge and a world
    executor.world = None
    records = [StepRecord(2, "rotate", "learned (SAC)", "success", 40),
               StepRecord(2, "dwell[hold]", "primitive", "success", 30)]
    executor._judge(SkillStep("rotate", {"angle_rad": -1.8}), records, Judge())
    assert records[0].outcome == "judge_rejected" and records[0].judged_by == "vlm"
    assert records[1].outcome == "success"
