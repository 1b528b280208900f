"""`vask run --mode waypoints` (the VLM-Planning baseline): waypoint validation, objects estimated from the camera
cloud alone, a VLM writing waypoints over a loopback OpenAI-compatible server, and the Cartesian controller's
commands bounded per step like everything else."""

from __future__ import annotations

import json
import math
import types

import numpy as np
import pytest

from msgs_py.semantic import SkillPlan, SkillStep
from sim_bridge.world import SimWorld
from vtdp_ros.planner.knowledge_base import load_vask_config
from vtdp_ros.planner.waypoints import (
    CartesianController,
    PerceptionError,
    WaypointPlanError,
    estimate_objects,
    load_waypoint_config,
    parse_waypoints,
    place_waypoints,
    vlm_waypoints,
)

OS_PLAN = SkillPlan("os", "stack", [SkillStep("grasp", {"target_object": "block", "target_lift_m": 0.05}),
                                    SkillStep("move", {"target_object": "platform"}),
                                    SkillStep("open", {"retreat_m": 0.05})], task="OS")
GOOD = {"reasoning": "r", "waypoints": [{"position_m": [0.45, 0.0, 0.2], "gripper": "open"},
                                        {"position_m": [0.45, 0.0, 0.1], "gripper": "close", "yaw_rad": 0.3,
                                         "roll_rad": 0.0, "description": "down"}]}


@pytest.fixture(scope="module")
def world():
    with SimWorld(seed=0) as w:
        yield w


@pytest.fixture(scope="module")
def setup():
    return load_waypoint_config(), load_vask_config()


def _parse(text: str, setup) -> object:
    config, vask = setup
    return parse_waypoints(text, "OS", "stack", vask.limits, config.max_waypoints)


def test_valid_waypoints_also_inside_prose_and_think(setup):
    plan = _parse(json.dumps(GOOD), setup)
    assert [w.gripper for w in plan.waypoints] == ["open", "close"] and plan.waypoints[1].yaw_rad == 0.3
    wrapped = f"<think>move down</think>Here you go:\n```json\n{json.dumps(GOOD)}\n```"
    assert _parse(wrapped, setup).waypoints == plan.waypoints


@pytest.mark.parametrize("change, says", [
    (lambda d: d["waypoints"][0].update(position_m=[0.45, 0.0, float("nan")]), "NaN"),
    (lambda d: d["waypoints"][0].update(position_m=[2.0, 0.0, 0.2]), "outside the workspace"),
    (lambda d: d["waypoints"][0].update(gripper="half"), "gripper must be one of"),
    (lambda d: d["waypoints"][0].update(position_m=[0.4, 0.1]), "list of 3 numbers"),
    (lambda d: d["waypoints"][1].update(roll_rad=7.0), "roll_rad must be a number in [-pi, pi]"),
    (lambda d: d.update(waypoints=d["waypoints"] * 30), "over the limit of 40"),
    (lambda d: d.update(steps=[]), "unknown keys"),
    (lambda d: d.update(waypoints=[]), "non-empty list"),
])
def test_bad_waypoints_are_rejected_naming_the_problem(setup, change, says):
    data = json.loads(json.dumps(GOOD))
    change(data)
    with pytest.raises(WaypointPlanError, match=None) as raised:
        _parse(json.dumps(data, allow_nan=True), setup)
    assert says in str(raised.value)


def test_objects_come_from_the_camera_cloud_alone(world, setup):
    config, _ = setup
    for task, names in (("OS", ("block", "platform")), ("PB", ("cup", "bowl"))):
        for seed in (0, 3):
            world.reset(task=task, seed=seed)
            frame = world.capture_camera()
            # only the cloud and the camera pose reach the estimator: no world, no task state
            only_cloud = types.SimpleNamespace(points_camera=frame.points_camera, T_base_camera=frame.T_base_camera)
            estimates = estimate_objects(only_cloud, task, config)
            state = world.task.privileged_state()  # the truth, for this check only
            for name in names:
                truth = np.asarray(state[f"{name}_position_m"])[:2]
                assert np.linalg.norm(np.asarray(estimates[name].centre_m[:2]) - truth) < 0.015, (task, seed, name)
    empty = types.SimpleNamespace(points_camera=np.zeros((0, 3)), T_base_camera=np.eye(4))
    with pytest.raises(PerceptionError, match="0 object cluster"):
        estimate_objects(empty, "OS", config)


def test_controller_commands_are_bounded_and_recorded(world, setup):
    config, vask = setup
    world.reset(task="OS", seed=0)
    estimates = estimate_objects(world.capture_camera(), "OS", config)
    plan = place_waypoints(OS_PLAN, estimates, config, vask.limits, world.robot.tcp_matrix()[:3, 3])
    assert [w.gripper for w in plan.waypoints].count("close") >= 1 and plan.waypoints[-1].gripper == "open"
    control = world.config.robot.control
    actions: list[np.ndarray] = []
    original = world.step

    def step(action):
        actions.append(np.asarray(action, float))
        return original(action)

    world.step = step
    try:
        result = CartesianController(world, world.task, config).execute(plan)
    finally:
        world.__dict__.pop("step", None)  # StepMeter.close drops instance wrappers itself
    assert actions and result.control_steps == sum(r.steps for r in result.records) > 20
    assert len(result.records) == len(plan.waypoints) and {r.kind for r in result.records} == {"waypoint controller"}
    for action in actions:
        assert np.linalg.norm(action[:3]) <= control.max_translation_m + 1e-9
        assert np.linalg.norm(action[3:6]) <= control.max_rotation_rad + 1e-9
        assert abs(action[6]) <= control.max_gripper_delta_m + 1e-12
    assert result.task_success == world.task.success() or result.protective_stop is not None
    assert (result.failure is None) == result.task_success


def test_vlm_writes_waypoints_and_gets_its_problems_back(world, setup):
    from vtdp_ros.planner.loopback_vlm import LoopbackVLMServer, ScriptedResponder
    from vtdp_ros.planner.service import with_endpoint
    from vtdp_ros.planner.vlm_client import ChatCompletionsClient

    config, vask = setup
    world.reset(task="OS", seed=0)
    estimates = estimate_objects(world.capture_camera(), "OS", config)
    bad = json.dumps({"waypoints": [{"position_m": [0.45, 0.0, 9.0], "gripper": "open"}]})
    responder = ScriptedResponder([bad, "Sure! " + json.dumps(GOOD)])
    with LoopbackVLMServer(responder) as server:
        endpoint = with_endpoint(vask, base_url=server.base_url, model=server.model)
        client = ChatCompletionsClient.from_endpoint(endpoint.vlm)
        plan, attempts = vlm_waypoints(client, endpoint, "stack the block", np.zeros((48, 64, 3), np.uint8), "OS",
                                       estimates, world.robot.tcp_matrix()[:3, 3], config, source=server.model)
    assert attempts == 2 and len(plan.waypoints) == 2
    first_text = responder.requests[0][1]["content"][0]["text"]
    assert "block" in first_text and "platform" in first_text  # the cloud-estimated objects are in the prompt
    retry = responder.requests[1][-1]["content"]
    assert "outside the workspace" in retry
    assert not math.isnan(plan.waypoints[0].position_m[2])


def test_open_lid_places_the_knob_arc_about_the_hinge(world, setup):
    """OP's plan names open_lid (the learned lid skill): its waypoints follow the knob's circle about the hinge
    to lid_angle_rad; without the knob held it is a clear plan error."""
    config, vask = setup
    world.reset(task="OP", seed=0)
    estimates = estimate_objects(world.capture_camera(), "OP", config)
    start = world.robot.tcp_pose()[0]
    grasp = SkillStep("grasp", {"target_object": "lid_handle", "target_lift_m": 0.0})
    plan = SkillPlan("op", "open", [grasp, SkillStep("open_lid", {"target_object": "lid_handle",
                                                                  "lid_angle_rad": 1.2})], task="OP")
    placed = place_waypoints(plan, estimates, config, vask.limits, start)
    arc = [np.asarray(w.position_m) for w in placed.waypoints if w.description.startswith("lid arc")]
    assert len(arc) == 6
    box = estimates["box"]
    hinge_xz = np.array([box.min_x_m, box.top_z_m - 0.045])
    knob = np.asarray([w.position_m for w in placed.waypoints if w.description.startswith("close on")][0])
    radius = np.hypot(*(knob[[0, 2]] - hinge_xz))
    swept = [math.atan2(p[2] - hinge_xz[1], p[0] - hinge_xz[0]) for p in [knob, *arc]]
    assert all(abs(np.hypot(*(p[[0, 2]] - hinge_xz)) - radius) < 1e-6 for p in arc)  # on the knob's circle
    assert swept[-1] - swept[0] == pytest.approx(1.2, abs=1e-6)  # to the plan's lid angle
    alone = SkillPlan("op", "open", [SkillStep("open_lid", {"target_object": "lid_handle"})], task="OP")
    with pytest.raises(WaypointPlanError, match="open_lid needs the lid's knob held"):
        place_waypoints(alone, estimates, config, vask.limits, start)
