"""plan_task over real loopback HTTP: correction rounds, failure with every raw answer kept, keyword planner."""

import json

import numpy as np
import pytest

from sim_bridge.config import config_dir, load_yaml
from vtdp_ros.planner.knowledge_base import build_messages
from vtdp_ros.planner.loopback_vlm import (
    APOLOGY,
    LoopbackVLMServer,
    ScriptedResponder,
    http_error_reply,
    instruction_of,
    keyword_planner,
)
from vtdp_ros.planner.plan_validation import parse_plan
from vtdp_ros.planner.vask import PlanningFailedError, plan_task
from vtdp_ros.planner.vlm_client import ChatCompletionsClient, VLMConnectionError

RGB = np.full((16, 20, 3), 128, np.uint8)
STACK = "Grasp the block and stack it onto the platform"
VALID = json.dumps({"reasoning": "gentle grasp, then move, then release", "steps": [
    {"skill": "grasp", "params": {"target_object": "block"}, "description": "grasp"},
    {"skill": "move", "params": {"target_object": "platform"}, "description": "carry"},
    {"skill": "open", "params": {}, "description": "release"}]})
UNKNOWN_SKILL = json.dumps({"reasoning": "r", "steps": [{"skill": "levitate", "params": {}}]})


def _client(server):
    return ChatCompletionsClient(server.base_url, server.model, timeout_s=10)


def _task_instructions():
    tasks = [load_yaml(path) for path in sorted((config_dir() / "tasks").glob("*.yaml"))]
    return [(task["name"], task["instruction"]) for task in tasks]


def test_a_rejected_plan_is_corrected_in_the_second_attempt(config, library):
    responder = ScriptedResponder([UNKNOWN_SKILL, VALID])
    with LoopbackVLMServer(responder) as server:
        result = plan_task(STACK, RGB, _client(server), library, config, task="OS")
    assert result.attempts == 2
    assert result.raw_answers == [UNKNOWN_SKILL, VALID]
    assert "unknown skill 'levitate'" in result.history[0].error and result.history[1].error is None
    assert [s.skill for s in result.plan.steps] == ["grasp", "move", "open"] and result.plan.task == "OS"
    assert result.reasoning == "gentle grasp, then move, then release"
    first, second = responder.requests
    assert second[: len(first)] == first  # the conversation is continued, not restarted
    assert second[len(first)] == {"role": "assistant", "content": UNKNOWN_SKILL}
    correction = second[len(first) + 1]
    assert correction["role"] == "user"
    assert correction["content"].startswith("Your plan was rejected:")
    assert "step 0.skill: unknown skill 'levitate'" in correction["content"]
    assert correction["content"].endswith("Answer again with a corrected JSON plan.")


def test_planning_fails_after_max_attempts_with_every_raw_answer(config, library):
    answers = ["Sorry, I can't see the block.", UNKNOWN_SKILL, "```json\n{\"steps\": []}\n```"]
    responder = ScriptedResponder(answers + [VALID])  # a fourth, valid answer is never asked for
    with LoopbackVLMServer(responder) as server:
        with pytest.raises(PlanningFailedError, match="no valid plan after 3 attempt") as info:
            plan_task(STACK, RGB, _client(server), library, config, task="OS")
    assert len(responder.requests) == config.vlm.max_plan_attempts == 3
    assert info.value.raw_answers == answers
    errors = [attempt.error for attempt in info.value.attempts]
    assert "not JSON" in errors[0] and "levitate" in errors[1] and "steps: missing or empty" in errors[2]
    assert "attempt 3: plan rejected" in str(info.value)


def test_a_server_error_stops_planning_and_keeps_earlier_answers(config, library):
    responder = ScriptedResponder([UNKNOWN_SKILL, http_error_reply(503, "maintenance")])
    with LoopbackVLMServer(responder) as server:
        with pytest.raises(PlanningFailedError, match="HTTP 503 .*maintenance") as info:
            plan_task(STACK, RGB, _client(server), library, config)
    assert info.value.raw_answers == [UNKNOWN_SKILL]
    assert len(responder.requests) == 2


def test_an_unreachable_endpoint_is_a_planning_failure_with_the_connection_error(config, library):
    with LoopbackVLMServer() as server:
        client = _client(server)
    with pytest.raises(PlanningFailedError, match="cannot reach") as info:
        plan_task(STACK, RGB, client, library, config)
    assert isinstance(info.value.__cause__, VLMConnectionError) and info.value.raw_answers == []


@pytest.mark.parametrize("task, instruction", _task_instructions())
def test_keyword_planner_plans_every_task_instruction(config, library, task, instruction):
    with LoopbackVLMServer() as server:  # the default responder: keyword_planner
        result = plan_task(instruction, RGB, _client(server), library, config, task=task)
    assert result.attempts == 1
    skills = [step.skill for step in result.plan.steps]
    objects = [step.params.get("target_object") for step in result.plan.steps]
    expected = {"OS": (["grasp", "move", "open"], "platform"),
                "OP": (["grasp", "open_lid", "open", "grasp", "move", "open"], "box"),
                "CP": (["horizontal_pull", "open", "grasp", "move", "open"], "drawer"),
                "PB": (["grasp", "move", "rotate", "rotate"], "bowl")}[task]
    assert skills == expected[0] and expected[1] in objects
    assert set(filter(None, objects)) <= set(config.objects_for(task))


def test_keyword_planner_opens_the_lid_with_open_lid(config, library):
    messages = build_messages(config, library, "Open the box and place the object inside", RGB, task="OP")
    plan = parse_plan(keyword_planner(messages), library, "box", scene_objects=config.objects_for("OP"))
    assert "rotate" not in [step.skill for step in plan.steps]
    assert plan.steps[1].skill == "open_lid"
    assert plan.steps[1].params == {"target_object": "lid_handle", "lid_angle_rad": pytest.approx(1.35)}


def test_keyword_planner_pours_with_a_large_tilt(config, library):
    messages = build_messages(config, library, "Pour the ball from the cup into the bowl", RGB, task="PB")
    plan = parse_plan(keyword_planner(messages), library, "pour", scene_objects=config.objects_for("PB"))
    assert plan.steps[2].skill == "rotate" and plan.steps[2].params["angle_rad"] == pytest.approx(-1.8)


def test_an_instruction_the_keyword_planner_does_not_understand_fails_planning(config, library):
    with LoopbackVLMServer() as server:
        with pytest.raises(PlanningFailedError) as info:
            plan_task("Juggle three oranges", RGB, _client(server), library, config)
        # Retries still carry the original instruction, so every answer is the apology.
        assert len(server.requests) == 3
    assert info.value.raw_answers == [APOLOGY] * 3
    assert all("answer: not JSON" in attempt.error for attempt in info.value.attempts)


def test_keyword_planner_uses_only_skills_the_prompt_offers(config, library):
    without_pull = {k: v for k, v in library.items() if k != "horizontal_pull"}
    messages = build_messages(config, without_pull, "Open the drawer and place the object inside", RGB)
    answer = keyword_planner(messages)
    assert "lacks" in answer and "horizontal_pull" in answer


def test_instruction_is_found_in_the_latest_user_message_that_has_one(config, library):
    messages = build_messages(config, library, "Open the box and place the object inside", RGB)
    messages += [{"role": "assistant", "content": "x"}, {"role": "user", "content": "Your plan was rejected"}]
    assert instruction_of(messages) == "Open the box and place the object inside"
    assert instruction_of([{"role": "user", "content": "stack the block"}]) == "stack the block"
