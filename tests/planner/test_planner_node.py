"""vlm_planner_node over DDS against a loopback VLM (the keyword planner: a rule table, not a VLM), and its
ROS-free core (vtdp_ros.planner.service).

In-process tests run the node in an rclpy context of its own on an executor thread, and talk to it from a
Probe node in another context, so every message crosses DDS; one test runs the node module as a process.
"""

from __future__ import annotations

import base64
import json
import signal
import subprocess
import sys
import threading
import time

import cv2
import numpy as np
import pytest
import rclpy
from graph.harness import Probe
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import String

from msgs_py import semantic
from msgs_py import topics as T
from msgs_py.images import image_to_msg
from vtdp_ros.nodes.vlm_planner_node import VLMPlannerNode
from vtdp_ros.planner.knowledge_base import load_vask_config
from vtdp_ros.planner.loopback_vlm import LoopbackVLMServer, instruction_of, keyword_planner
from vtdp_ros.planner.service import PLAN_STEP_INDEX, PLANNER_SKILL, LatestFrame, PlanningWorker, with_endpoint
from vtdp_ros.planner.vlm_client import ChatCompletionsClient
from vtdp_ros.skills.library import load_skill_library

RNG = np.random.default_rng(7)
RGB = RNG.integers(0, 256, (48, 64, 3), dtype=np.uint8)
INVALID_PLAN = json.dumps({"reasoning": "r", "steps": [{"skill": "levitate", "params": {}, "description": "float"}]})
JUGGLE = "Juggle the block"


def juggle_fails(messages: list[dict]) -> str:
    """Always an invalid plan (an unknown skill) for instructions about juggling; the keyword planner otherwise."""
    return INVALID_PLAN if "juggle" in instruction_of(messages).lower() else keyword_planner(messages)


# ---- the node over DDS ------------------------------------------------------------------------------------


@pytest.fixture
def start_planner(ros_domain: int):
    """start_planner(server, **parameters) -> the node, spinning in its own context; all torn down afterwards."""
    started = []

    def start(server: LoopbackVLMServer, **parameters: object) -> VLMPlannerNode:
        context = rclpy.Context()
        rclpy.init(context=context)
        # image_timeout_s 5 s: a loaded machine can take over a second between two requests of one test.
        values = {"base_url": server.base_url, "model": server.model, "image_timeout_s": 5.0, **parameters}
        node = VLMPlannerNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        thread = threading.Thread(target=executor.spin, name="planner-executor")
        thread.start()
        started.append((context, node, executor, thread))
        return node

    yield start
    for context, node, executor, thread in started:
        node.close()
        executor.shutdown()
        thread.join(10)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        assert not thread.is_alive()
    assert not [t for t in threading.enumerate() if t.name == "vask-planner"]


@pytest.fixture
def probe(ros_domain: int):
    probe = Probe("planner_test_probe")
    yield probe
    probe.close()


def _connect(probe: Probe, timeout_s: float = 10.0) -> tuple:
    subs = [probe.node.create_subscription(spec.msg_class, spec.name, probe.messages[spec.name].append,
                                           T.qos_profile(spec.qos)) for spec in (T.SKILL_PLAN, T.PLANNER_STATUS)]
    images = probe.publisher(T.CAMERA_COLOR, wait_for_subscribers_s=timeout_s)
    requests = probe.publisher(T.PLAN_REQUEST, wait_for_subscribers_s=timeout_s)
    assert probe.wait_matched(subs, timeout_s), "the planner's publishers never matched"
    return images, requests


def _plans(probe: Probe) -> list[semantic.SkillPlan]:
    return [semantic.decode(m, expected=semantic.SkillPlan) for m in probe.messages[T.SKILL_PLAN.name]]


def _statuses(probe: Probe) -> list[semantic.SkillStatus]:
    return [semantic.decode(m, expected=semantic.SkillStatus) for m in probe.messages[T.PLANNER_STATUS.name]]


def _wait_plan(probe: Probe, plan_id: str, timeout_s: float = 20.0) -> semantic.SkillPlan:
    assert probe.spin_until(lambda: any(p.plan_id == plan_id for p in _plans(probe)), timeout_s), _statuses(probe)
    return next(p for p in _plans(probe) if p.plan_id == plan_id)


def _wait_status(probe: Probe, plan_id: str, state: str, timeout_s: float = 20.0) -> semantic.SkillStatus:
    def found() -> list:
        return [s for s in _statuses(probe) if s.plan_id == plan_id and s.state == state]

    assert probe.spin_until(lambda: bool(found()), timeout_s), _statuses(probe)
    return found()[0]


def _posted_rgb(server: LoopbackVLMServer, index: int) -> np.ndarray:
    """The scene image of the ``index``-th chat request, decoded from its PNG data URL."""
    posts = [r for r in server.requests if r.method == "POST"]
    url = posts[index].body["messages"][1]["content"][1]["image_url"]["url"]
    png = np.frombuffer(base64.b64decode(url.split(",", 1)[1]), np.uint8)
    return cv2.cvtColor(cv2.imdecode(png, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def _request(task: str, request_id: str, instruction: str = "") -> String:
    return semantic.encode(semantic.TaskRequest(task=task, instruction=instruction, request_id=request_id))


def test_plans_two_tasks_from_the_newest_image_and_latches_the_last_plan(start_planner, probe) -> None:
    with LoopbackVLMServer() as server:
        start_planner(server)
        images, requests = _connect(probe)
        images.publish(image_to_msg(np.zeros_like(RGB), "rgb8", T.CAMERA_COLOR.frame_id))
        images.publish(image_to_msg(RGB, "rgb8", T.CAMERA_COLOR.frame_id))  # the newest frame is the one planned on
        probe.spin_for(0.3)
        requests.publish(_request("CP", "cp-1"))
        cp = _wait_plan(probe, "cp-1")
        requests.publish(_request("OS", "os-1"))
        os_plan = _wait_plan(probe, "os-1")
        posts = [r for r in server.requests if r.method == "POST"]
        assert np.array_equal(_posted_rgb(server, 0), RGB) and np.array_equal(_posted_rgb(server, 1), RGB)
    assert cp.task == "CP" and cp.instruction == "Open the drawer and place the object inside"  # config default
    assert [s.skill for s in cp.steps][0] == "horizontal_pull"
    assert [s.skill for s in cp.steps] == ["horizontal_pull", "open", "grasp", "move", "open"]
    assert [s.skill for s in os_plan.steps] == ["grasp", "move", "open"] and os_plan.task == "OS"
    assert len(posts) == 2 and posts[0].body["model"] == server.model
    for plan_id, skills in (("cp-1", "horizontal_pull -> open"), ("os-1", "grasp -> move -> open")):
        assert _wait_status(probe, plan_id, "running").step_index == PLAN_STEP_INDEX
        done = _wait_status(probe, plan_id, "succeeded")
        assert done.skill == PLANNER_SKILL and skills in done.message and "1 attempt" in done.message
    late = probe.node.create_subscription(T.SKILL_PLAN.msg_class, T.SKILL_PLAN.name,
                                          probe.messages["late"].append, T.qos_profile(T.SKILL_PLAN.qos))
    assert probe.spin_until(lambda: bool(probe.messages["late"]), 10), "a late subscriber got no latched plan"
    assert [semantic.decode(m).plan_id for m in probe.messages["late"]] == ["os-1"]  # the last plan only
    probe.node.destroy_subscription(late)


def test_a_plan_that_stays_invalid_fails_with_the_problem_and_the_node_keeps_planning(start_planner, probe) -> None:
    with LoopbackVLMServer(juggle_fails) as server:
        start_planner(server, max_plan_attempts=2)
        images, requests = _connect(probe)
        images.publish(image_to_msg(RGB, "rgb8", T.CAMERA_COLOR.frame_id))
        probe.spin_for(0.3)
        requests.publish(_request("OS", "juggle-1", JUGGLE))
        failed = _wait_status(probe, "juggle-1", "failed")
        assert len([r for r in server.requests if r.method == "POST"]) == 2  # max_plan_attempts from the parameter
        requests.publish(_request("OS", "os-2"))
        plan = _wait_plan(probe, "os-2")
    assert "no valid plan after 2 attempt(s)" in failed.message
    assert "unknown skill 'levitate'" in failed.message and failed.skill == PLANNER_SKILL
    assert not any(p.plan_id == "juggle-1" for p in _plans(probe))
    assert [s.skill for s in plan.steps] == ["grasp", "move", "open"]


def test_malformed_requests_are_reported_by_field_and_do_not_stop_the_node(start_planner, probe) -> None:
    with LoopbackVLMServer() as server:
        start_planner(server)
        images, requests = _connect(probe)
        images.publish(image_to_msg(RGB, "rgb8", T.CAMERA_COLOR.frame_id))
        requests.publish(String(data="{not json"))
        requests.publish(String(data='{"kind": "task_request", "version": 1, "task": "OS", "seed": "3"}'))
        assert probe.spin_until(lambda: len([s for s in _statuses(probe) if s.state == "failed"]) == 2, 10)
        requests.publish(_request("PB", "pb-1"))
        plan = _wait_plan(probe, "pb-1")
    rejected = [s for s in _statuses(probe) if s.state == "failed"]
    assert all(s.plan_id == "" and "rejected task request" in s.message for s in rejected)
    assert "field 'data'" in rejected[0].message and "field 'seed'" in rejected[1].message
    assert [s.skill for s in plan.steps][:2] == ["grasp", "move"] and plan.task == "PB"


def test_without_a_camera_image_the_request_fails_naming_the_topic(start_planner, probe) -> None:
    with LoopbackVLMServer() as server:
        start_planner(server, image_timeout_s=0.5)
        images, requests = _connect(probe)
        requests.publish(_request("OS", "blind-1"))
        failed = _wait_status(probe, "blind-1", "failed")
        assert not [r for r in server.requests if r.method == "POST"]  # the VLM is not asked without a scene
        images.publish(image_to_msg(np.ascontiguousarray(RGB[:, :, ::-1]), "bgr8", T.CAMERA_COLOR.frame_id))
        probe.spin_for(0.3)
        requests.publish(_request("OS", "os-3"))
        _wait_plan(probe, "os-3")
        assert np.array_equal(_posted_rgb(server, 0), RGB)  # the bgr8 frame, flipped to RGB
    assert T.CAMERA_COLOR.name in failed.message and "image_timeout_s" in failed.message


def test_the_node_module_runs_as_a_process_and_stops_on_ctrl_c(ros_processes, probe) -> None:
    with LoopbackVLMServer() as server:
        proc = ros_processes.start(
            [sys.executable, "-m", "vtdp_ros.nodes.vlm_planner_node", "--ros-args",
             "-p", f"base_url:={server.base_url}", "-p", f"model:={server.model}"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        images, requests = _connect(probe, timeout_s=60)
        images.publish(image_to_msg(RGB, "rgb8", T.CAMERA_COLOR.frame_id))
        probe.spin_for(0.3)
        requests.publish(_request("OP", "op-1"))
        plan = _wait_plan(probe, "op-1", timeout_s=30)
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=20)
        output = proc.stdout.read()
        started = f"planning with the endpoint planner: {server.model} at {server.base_url}"
    assert code == 0, output
    assert [s.skill for s in plan.steps][:2] == ["grasp", "open_lid"]  # the knob, then the lid along its arc
    assert started in output, output


# ---- the ROS-free core ------------------------------------------------------------------------------------


def test_latest_frame_is_fresh_or_waited_for() -> None:
    frames = LatestFrame()
    start = time.monotonic()
    assert frames.fresh(0.2) is None and time.monotonic() - start >= 0.2
    frames.put("old")
    assert frames.fresh(0.5) == "old"
    time.sleep(0.5)
    timer = threading.Timer(0.05, frames.put, args=("new",))
    timer.start()
    assert frames.fresh(0.45) == "new"  # "old" is too old: the next frame is waited for
    timer.join()


def test_endpoint_overrides_are_checked() -> None:
    config = load_vask_config()
    changed = with_endpoint(config, base_url="http://127.0.0.1:1234/v1/", model="m", max_plan_attempts=5,
                            timeout_s=3)
    assert changed.vlm.base_url == "http://127.0.0.1:1234/v1" and changed.vlm.max_plan_attempts == 5
    assert changed.vlm.model == "m" and changed.operational_context == config.operational_context
    with pytest.raises(ValueError, match="base_url and model go together"):
        with_endpoint(config, base_url="http://127.0.0.1:1234/v1")  # the shipped config has no model
    for bad, field in (({"base_url": "ftp://x"}, "base_url"), ({"max_plan_attempts": 0}, "max_plan_attempts"),
                       ({"timeout_s": 0.0}, "timeout_s"), ({"model": " "}, "model")):
        with pytest.raises(ValueError, match=field):
            with_endpoint(config, **bad)


def test_worker_logs_every_attempt_and_reports_bad_requests() -> None:
    config = with_endpoint(load_vask_config(), max_plan_attempts=2)
    logs, plans, statuses = [], [], []
    frames = LatestFrame()
    frames.put(RGB)
    with LoopbackVLMServer(juggle_fails) as server:
        worker = PlanningWorker(config, load_skill_library(), ChatCompletionsClient(server.base_url, server.model),
                                frames, to_rgb=np.asarray, on_plan=plans.append, on_status=statuses.append,
                                log=lambda level, text: logs.append((level, text)), image_timeout_s=0.5)
        try:
            assert worker.handle(semantic.TaskRequest("OS", instruction=JUGGLE, request_id="j")) is None
            assert worker.handle(semantic.TaskRequest("XX", request_id="x")) is None  # no config, no instruction
            assert worker.handle(semantic.TaskRequest("OS", request_id="ok")).plan_id == "ok"
        finally:
            assert worker.close()
    attempts = [text for level, text in logs if level == "warn"]
    assert len(attempts) == 2 and all("unknown skill 'levitate'" in text for text in attempts)
    assert attempts[0].startswith("plan j attempt 1:") and "answer: " in attempts[0]
    assert [(s.plan_id, s.state) for s in statuses] == [("j", "running"), ("j", "failed"), ("x", "running"),
                                                        ("x", "failed"), ("ok", "running"), ("ok", "succeeded")]
    assert "no instruction given and none configured for task 'XX'" in statuses[3].message
    assert [p.plan_id for p in plans] == ["ok"]
