"""The planning service behind vlm_planner_node (ROS-free): the newest camera frame, a request queue, one worker.

The node hands it decoded TaskRequests and camera frames (opaque: the node's ``to_rgb`` turns one into an RGB
array only when a request needs it). A worker thread plans the requests one after the other, because
``plan_task`` takes seconds against a real VLM and must not block the executor that delivers the frames.
Results go out through callbacks: ``on_plan(SkillPlan)`` and ``on_status(SkillStatus)``: "running" when a
request is taken up, then "succeeded" or "failed" with the reason. A planner status is about the plan as a
whole: ``step_index`` is :data:`PLAN_STEP_INDEX` and ``skill`` is :data:`PLANNER_SKILL`.
"""

from __future__ import annotations

import dataclasses
import queue
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from msgs_py.semantic import SkillPlan, SkillStatus, TaskRequest
from vtdp_ros.planner.knowledge_base import VASKConfig, parse_endpoint
from vtdp_ros.planner.vask import ChatClient, PlanningFailedError, plan_task
from vtdp_ros.skills.library import SkillEntry

PLANNER_SKILL = "vask_planner"
PLAN_STEP_INDEX = -1
_ANSWER_EXCERPT_CHARS = 300

Log = Callable[[str, str], None]  # (level: "info" | "warn" | "error", text)


def with_endpoint(config: VASKConfig, **changes: Any) -> VASKConfig:
    """``config`` with fields of its ``vlm`` endpoint replaced (node parameters, CLI flags), checked exactly like
    the file's ``vlm`` section (ConfigError, a ValueError, naming the field)."""
    endpoint = parse_endpoint({**dataclasses.asdict(config.vlm), **changes}, "vlm")
    return dataclasses.replace(config, vlm=endpoint)


def task_instruction(task: str, instruction: str = "") -> str:
    """``instruction``, or when it is empty the ``instruction:`` of config/tasks/<task>.yaml (ValueError if none)."""
    if instruction.strip():
        return instruction.strip()
    from sim_bridge.tasks.config import load_task_config

    try:
        return load_task_config(task).instruction
    except ValueError as error:  # ConfigError: unknown task name or a broken task file
        raise ValueError(f"no instruction given and none configured for task {task!r}: {error}") from None


class LatestFrame:
    """The newest camera frame and when it arrived (monotonic clock); thread-safe."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._cond = threading.Condition()
        self._frame: Any = None
        self._arrived = float("-inf")

    def put(self, frame: Any) -> None:
        with self._cond:
            self._frame, self._arrived = frame, self._clock()
            self._cond.notify_all()

    def fresh(self, timeout_s: float) -> Any | None:
        """The newest frame if it arrived at most ``timeout_s`` ago, else the next one within ``timeout_s``."""
        with self._cond:
            deadline = self._clock() + timeout_s
            while self._frame is None or self._clock() - self._arrived > timeout_s:
                remaining = deadline - self._clock()
                if remaining <= 0:
                    return None
                self._cond.wait(remaining)
            return self._frame


class PlanningWorker:
    """Plans TaskRequests on its own thread, one at a time, in arrival order; never dies of a bad request."""

    def __init__(self, config: VASKConfig, library: Mapping[str, SkillEntry], client: ChatClient,
                 frames: LatestFrame, to_rgb: Callable[[Any], np.ndarray], on_plan: Callable[[SkillPlan], None],
                 on_status: Callable[[SkillStatus], None], log: Log, image_timeout_s: float,
                 image_source: str = "the camera") -> None:
        if not image_timeout_s > 0:
            raise ValueError(f"image_timeout_s: must be > 0, got {image_timeout_s!r}")
        self.config, self.library, self.client = config, library, client
        self.frames, self.to_rgb = frames, to_rgb
        self._on_plan, self._on_status, self._log = on_plan, on_status, log
        self.image_timeout_s, self.image_source = float(image_timeout_s), image_source
        self._queue: queue.Queue[TaskRequest | None] = queue.Queue()
        self._closed = threading.Event()
        # A daemon thread: a request stuck in a slow VLM call (timeout_s) must not hold up the process's exit.
        self._thread = threading.Thread(target=self._run, name="vask-planner", daemon=True)
        self._thread.start()

    def submit(self, request: TaskRequest) -> None:
        if not self._closed.is_set():
            self._queue.put(request)

    def close(self, timeout_s: float = 5.0) -> bool:
        """Stop taking requests; join the thread (True when it ended within ``timeout_s``)."""
        self._closed.set()
        self._queue.put(None)
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def reject(self, plan_id: str, message: str) -> None:
        """Report a request that cannot be planned (e.g. malformed) as a failed planner status."""
        self._log("error", message)
        self._status(plan_id, "failed", message)

    def _run(self) -> None:
        while (request := self._queue.get()) is not None:
            if self._closed.is_set():
                return
            try:
                self.handle(request)
            except Exception as error:  # a bug must not end the service; report it with the request
                try:
                    self.reject(request.request_id, f"planning crashed: {type(error).__name__}: {error}")
                except Exception:  # reporting failed too (e.g. the node is going down): keep serving
                    traceback.print_exc()

    def handle(self, request: TaskRequest) -> SkillPlan | None:
        """Plan one request; publishes through the callbacks and returns the plan (None on failure)."""
        plan_id = request.request_id or uuid.uuid4().hex
        self._status(plan_id, "running", f"planning task {request.task!r}")
        # The frame first: the scene as it is when the request is taken up (looking up the task's instruction
        # may import the task code, which takes a while on a loaded machine).
        frame = self.frames.fresh(self.image_timeout_s)
        try:
            instruction = task_instruction(request.task, request.instruction)
        except ValueError as error:
            return self.reject(plan_id, f"plan {plan_id}: {error}")
        if frame is None:
            return self.reject(plan_id, f"plan {plan_id}: no camera image on {self.image_source} within "
                                        f"{self.image_timeout_s:g} s (image_timeout_s); nothing planned")
        try:
            rgb = self.to_rgb(frame)
        except ValueError as error:
            return self.reject(plan_id, f"plan {plan_id}: camera image unusable: {error}")
        try:
            result = plan_task(instruction, rgb, self.client, self.library, self.config, task=request.task,
                               plan_id=plan_id)
        except PlanningFailedError as error:
            for index, attempt in enumerate(error.attempts):
                answer = (attempt.raw_answer or "")[:_ANSWER_EXCERPT_CHARS]
                self._log("warn", f"plan {plan_id} attempt {index + 1}: {attempt.error}"
                                  + (f"\n  answer: {answer!r}" if answer else ""))
            return self.reject(plan_id, f"plan {plan_id}: {error}")
        except ValueError as error:  # e.g. an image the prompt builder cannot encode
            return self.reject(plan_id, f"plan {plan_id}: {error}")
        plan = result.plan
        skills = " -> ".join(step.skill for step in plan.steps)
        if not self._closed.is_set():
            self._on_plan(plan)
        self._log("info", f"plan {plan_id} for {request.task or 'the instruction'}: {skills} "
                          f"({result.attempts} attempt(s))")
        self._status(plan_id, "succeeded", f"{len(plan.steps)} steps after {result.attempts} attempt(s): {skills}")
        return plan

    def _status(self, plan_id: str, state: str, message: str) -> None:
        if not self._closed.is_set():
            self._on_status(SkillStatus(plan_id=plan_id, step_index=PLAN_STEP_INDEX, skill=PLANNER_SKILL,
                                        state=state, message=message))  # type: ignore[arg-type]
