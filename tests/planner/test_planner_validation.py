"""parse_plan: accepted answers, defaults, and every kind of rejection (named by step and field)."""

import json

import pytest

from msgs_py.semantic import SkillPlan
from vtdp_ros.planner.plan_validation import PlanValidationError, parse_plan

INSTRUCTION = "Grasp the block and stack it onto the platform"
STACK = [{"skill": "grasp", "params": {"target_object": "block"}, "description": "grasp the block"},
         {"skill": "move", "params": {"target_object": "platform"}, "description": "above the platform"},
         {"skill": "open", "params": {}, "description": "release"}]


def answer(steps, reasoning="grasp with gentle normal force"):
    return json.dumps({"reasoning": reasoning, "steps": steps})


def rejection(text, library, **kwargs):
    with pytest.raises(PlanValidationError) as info:
        parse_plan(text, library, INSTRUCTION, **kwargs)
    return str(info.value)


def test_a_valid_plan_parses_with_defaults_filled(library):
    plan = parse_plan(answer(STACK), library, INSTRUCTION, task="OS", plan_id="p1")
    assert isinstance(plan, SkillPlan)
    assert (plan.plan_id, plan.instruction, plan.task) == ("p1", INSTRUCTION, "OS")
    assert [s.skill for s in plan.steps] == ["grasp", "move", "open"]
    assert plan.steps[0].params == {"target_object": "block", "target_lift_m": 0.05}  # default filled
    assert plan.steps[2].params == {"retreat_m": 0.05}
    assert plan.steps[1].description == "above the platform"
    assert parse_plan(answer(STACK), library, INSTRUCTION).plan_id  # a fresh id when none is given


def test_a_given_value_wins_over_the_default(library):
    steps = [dict(STACK[0], params={"target_object": "block", "target_lift_m": 0.1})] + STACK[1:]
    assert parse_plan(answer(steps), library, INSTRUCTION).steps[0].params["target_lift_m"] == 0.1


def test_fenced_answers_and_skill_names_are_accepted(library):
    steps = [{"skill": "Horizontal pull", "params": {"target_object": "drawer_handle", "opening_m": 0.14}},
             {"skill": "OPEN"}, {"skill": "grasp", "params": {"target_object": "object"}},
             {"skill": "Move", "params": {"target_position_m": [0.6, 0.1, 0.1]}},
             {"skill": "Lateral move", "params": {"heading_rad": 0, "distance_m": 0.05}}, {"skill": "open"}]
    text = "Here is the plan:\n```json\n" + answer(steps) + "\n```\n"
    plan = parse_plan(text, library, "Open the drawer and place the object inside")
    assert [s.skill for s in plan.steps] == ["horizontal_pull", "open", "grasp", "move", "lateral_move", "open"]
    assert plan.steps[1].params == {"retreat_m": 0.05} and plan.steps[1].description == ""
    assert parse_plan("```\n" + answer(STACK) + "\n```", library, INSTRUCTION).steps[0].skill == "grasp"


@pytest.mark.parametrize("text, expected", [
    ("I'm sorry, I cannot help with that.", "answer: not JSON"),
    ("```json\n{\"steps\": [\n```", "answer: not JSON"),
    ('["grasp", "move"]', "answer: the JSON is a list"),
    ('{"reasoning": "x"}', "steps: missing or empty"),
    ('{"reasoning": "x", "steps": []}', "steps: missing or empty"),
    ('{"steps": "grasp, move"}', "steps: missing or empty"),
])
def test_answers_that_are_not_plans(library, text, expected):
    assert expected in rejection(text, library)


def test_unknown_skill_lists_the_known_ids(library):
    message = rejection(answer([{"skill": "push", "params": {}}] + STACK), library)
    assert "step 0.skill: unknown skill 'push' (known: grasp, rotate, move, lateral_move, horizontal_pull, open_lid, " \
           "open)" \
        in message


def test_every_parameter_problem_is_reported_at_once(library):
    steps = [{"skill": "grasp", "params": {"target_object": "block", "force_n": 3}},
             {"skill": "rotate", "params": {"angle_rad": "ninety degrees"}},
             {"skill": "rotate", "params": {"angle_rad": 2.5}},
             {"skill": "move", "params": {"target_position_m": [0.5, 0.1]}},
             {"skill": "move", "params": {"target_position_m": [0.5, "up", 0.1]}},
             {"skill": "move", "params": {}},
             {"skill": "lateral_move", "params": {"heading_rad": 0.0}},
             {"skill": "rotate", "params": {"angle_rad": True}},
             {"skill": "open", "params": {"retreat_m": -0.1}},
             {"skill": "grasp", "params": {"target_object": 7}},
             {"skill": "grasp", "params": {}}]
    problems = rejection(answer(steps), library)
    for expected in [
        "step 0 (grasp).params.force_n: unknown parameter (parameters of grasp: target_object, target_lift_m)",
        'step 1 (rotate).params.angle_rad: expected a number, got "ninety degrees"',
        "step 2 (rotate).params.angle_rad: 2.5 is out of range [-1.8, 1.8]",
        "step 3 (move).params.target_position_m: expected an array of 3 numbers, got 2 items",
        'step 4 (move).params.target_position_m: item 1: expected a number, got "up"',
        "step 5 (move).params: needs target_position_m or target_object",
        "step 6 (lateral_move).params.distance_m: missing required parameter",
        "step 7 (rotate).params.angle_rad: expected a number, got true",
        "step 8 (open).params.retreat_m: -0.1 is out of range [0.0, 0.15]",
        "step 9 (grasp).params.target_object: expected a string, got 7",
        "step 10 (grasp).params.target_object: missing required parameter",
    ]:
        assert expected in problems
    assert problems.startswith("plan rejected (")


def test_malformed_steps_are_named(library):
    steps = ["grasp", {"params": {}}, {"skill": "open", "params": [0.05]}, {"skill": "open", "speed": 1}]
    problems = rejection(answer(steps), library)
    assert "step 0: must be an object" in problems
    assert "step 1.skill: missing or not a string" in problems
    assert "step 2 (open).params: must be an object, got list" in problems
    assert "step 3 (open): unknown field(s) ['speed']" in problems


def test_move_before_grasp_is_infeasible(library):
    steps = [STACK[1], STACK[0], STACK[2]]
    problems = rejection(answer(steps), library)
    assert "step 0 (move): needs the gripper holding, but it is empty" in problems


def test_grasp_while_holding_is_infeasible(library):
    steps = [STACK[0], dict(STACK[0], params={"target_object": "platform"}), STACK[1], STACK[2]]
    assert "step 1 (grasp): needs the gripper empty, but it is holding" in rejection(answer(steps), library)


def test_open_with_nothing_held_and_pull_while_holding_are_infeasible(library):
    pull = {"skill": "horizontal_pull", "params": {"opening_m": 0.1}}
    problems = rejection(answer([{"skill": "open"}, STACK[0], pull]), library)
    assert "step 0 (open): needs the gripper holding or clamping, but it is empty" in problems
    assert "step 2 (horizontal_pull): needs the gripper empty, but it is holding" in problems


def test_moving_a_clamped_handle_is_infeasible(library):
    steps = [{"skill": "horizontal_pull", "params": {"opening_m": 0.1}}, STACK[1], {"skill": "open"}]
    assert "step 1 (move): needs the gripper holding, but it is clamping" in rejection(answer(steps), library)


def test_feasibility_is_not_judged_across_an_unknown_skill(library):
    # After an unknown skill the gripper state is unknown: only the unknown skill is reported.
    steps = [STACK[0], {"skill": "teleport"}, STACK[1], STACK[2]]
    problems = rejection(answer(steps), library)
    assert "plan rejected (1 problem)" in problems and "unknown skill 'teleport'" in problems


def test_target_objects_are_checked_against_the_scene(library):
    steps = [dict(STACK[0], params={"target_object": "red cube"})] + STACK[1:]
    problems = rejection(answer(steps), library, scene_objects=["block", "platform"])
    assert "step 0 (grasp).params.target_object: 'red cube' is not an object of this task's scene " \
           "(known: block, platform)" in problems
    assert parse_plan(answer(steps), library, INSTRUCTION).steps[0].params["target_object"] == "red cube"


def test_the_rejection_is_a_value_error_with_the_problem_list(library):
    with pytest.raises(ValueError) as info:
        parse_plan(answer([STACK[1]]), library, INSTRUCTION)
    assert info.value.problems == ["step 0 (move): needs the gripper holding, but it is empty"]
