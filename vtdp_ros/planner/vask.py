"""The VASK planning loop: ask the VLM, validate, and send rejected plans back for correction."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from msgs_py.semantic import SkillPlan
from vtdp_ros.planner.knowledge_base import VASKConfig, build_messages
from vtdp_ros.planner.plan_validation import PlanValidationError, extract_plan_json, parse_plan
from vtdp_ros.planner.vlm_client import VLMError
from vtdp_ros.skills.library import SkillEntry

REJECTION_TEMPLATE = "Your plan was rejected:\n{errors}\nAnswer again with a corrected JSON plan."


class ChatClient(Protocol):
    def complete(self, messages: list[dict[str, Any]]) -> str: ...


@dataclasses.dataclass
class Attempt:
    """One request to the VLM: its raw answer (None when the request itself failed) and why it failed."""

    raw_answer: str | None
    error: str | None = None


@dataclasses.dataclass
class PlanResult:
    plan: SkillPlan
    attempts: int
    raw_answers: list[str]
    history: list[Attempt]
    reasoning: str = ""


class PlanningFailedError(RuntimeError):
    """No valid plan: every attempt's raw answer and error is kept in ``attempts``."""

    def __init__(self, message: str, attempts: list[Attempt]) -> None:
        self.attempts = list(attempts)
        self.raw_answers = [a.raw_answer for a in attempts if a.raw_answer is not None]
        details = "\n".join(f"attempt {i + 1}: {a.error}" for i, a in enumerate(attempts))
        super().__init__(f"{message}\n{details}" if details else message)


def plan_task(instruction: str, rgb: np.ndarray, client: ChatClient, library: Mapping[str, SkillEntry],
              config: VASKConfig, task: str = "", plan_id: str | None = None) -> PlanResult:
    """Plan ``instruction`` for the scene in ``rgb``; up to ``config.vlm.max_plan_attempts`` requests.

    A rejected plan is answered with its validation errors and asked again. A transport or server error
    (VLMError) ends planning at once, as PlanningFailedError carrying the attempts so far (it is the
    exception's ``__cause__``): retrying a dead endpoint only adds timeouts.
    """
    messages = build_messages(config, library, instruction, rgb, task)
    scene_objects = config.objects_for(task)
    history: list[Attempt] = []
    for _ in range(config.vlm.max_plan_attempts):
        try:
            answer = client.complete(messages)
        except VLMError as error:
            history.append(Attempt(None, f"VLM request failed: {error}"))
            raise PlanningFailedError(f"planning stopped after {len(history)} attempt(s)", history) from error
        try:
            plan = parse_plan(answer, library, instruction, task=task, plan_id=plan_id, scene_objects=scene_objects)
        except PlanValidationError as error:
            history.append(Attempt(answer, str(error)))
            messages = messages + [{"role": "assistant", "content": answer},
                                   {"role": "user", "content": REJECTION_TEMPLATE.format(errors=error)}]
            continue
        history.append(Attempt(answer))
        reasoning = extract_plan_json(answer).get("reasoning", "")
        return PlanResult(plan=plan, attempts=len(history), raw_answers=[a.raw_answer for a in history if a.raw_answer],
                          history=history, reasoning=reasoning if isinstance(reasoning, str) else "")
    raise PlanningFailedError(f"no valid plan after {len(history)} attempt(s)", history)
