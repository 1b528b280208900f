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
    # Counted apart: plans the validator rejected (planning failures) vs the client's infrastructure
    # events during this planning (retries, HTTP 429/5xx, timeouts, JSON-mode fall-backs).
    rejected_plans: int = 0
    infrastructure: dict[str, int] = dataclasses.field(default_factory=dict)


class PlanningFailedError(RuntimeError):
    """No valid plan: every attempt's raw answer and error is kept in ``attempts``.

    ``infrastructure_failure`` tells an endpoint that failed (the ``__cause__`` is the VLMError) from a
    planner whose answers were all rejected; ``infrastructure`` counts the client's events either way.
    """

    def __init__(self, message: str, attempts: list[Attempt], infrastructure: dict[str, int] | None = None,
                 infrastructure_failure: bool = False) -> None:
        self.attempts = list(attempts)
        self.raw_answers = [a.raw_answer for a in attempts if a.raw_answer is not None]
        self.rejected_plans = len(self.raw_answers)
        self.infrastructure = dict(infrastructure or {})
        self.infrastructure_failure = infrastructure_failure
        details = "\n".join(f"attempt {i + 1}: {a.error}" for i, a in enumerate(attempts))
        super().__init__(f"{message}\n{details}" if details else message)


class UnplannableInstructionError(ValueError):
    """An offline planner cannot ground the instruction in this scene: ``subject`` names the object or the
    goal it could not find or satisfy (it never substitutes another object)."""

    def __init__(self, message: str, subject: str) -> None:
        super().__init__(message)
        self.subject = subject


def _stats_delta(client: Any, before: dict[str, int]) -> dict[str, int]:
    after = dict(getattr(client, "stats", {}) or {})
    return {key: after[key] - before.get(key, 0) for key in sorted(after) if after[key] != before.get(key, 0)}


def plan_task(instruction: str, rgb: np.ndarray, client: ChatClient, library: Mapping[str, SkillEntry],
              config: VASKConfig, task: str = "", plan_id: str | None = None) -> PlanResult:
    """Plan ``instruction`` for the scene in ``rgb``; up to ``config.vlm.max_plan_attempts`` requests.

    A rejected plan is answered with its validation errors and asked again. Transient transport errors
    are retried inside the client (backoff, Retry-After); one that still fails (VLMError) ends planning,
    as PlanningFailedError with ``infrastructure_failure`` set, carrying the attempts so far (the VLMError
    is the exception's ``__cause__``). An offline planner that cannot ground the instruction raises
    UnplannableInstructionError (no retry: the same instruction and scene give the same answer).
    """
    if len(instruction) > config.limits.max_text_chars:
        raise ValueError(f"the instruction has {len(instruction)} characters, over the limit of "
                         f"{config.limits.max_text_chars} (limits.max_text_chars in config/vask.yaml)")
    messages = build_messages(config, library, instruction, rgb, task)
    scene_objects = config.objects_for(task)
    history: list[Attempt] = []
    before = dict(getattr(client, "stats", {}) or {})
    for _ in range(config.vlm.max_plan_attempts):
        try:
            answer = client.complete(messages)
        except VLMError as error:
            history.append(Attempt(None, f"VLM request failed: {error}"))
            raise PlanningFailedError(f"planning stopped after {len(history)} attempt(s): the endpoint failed "
                                      "(an infrastructure error, not a planning failure)", history,
                                      _stats_delta(client, before), infrastructure_failure=True) from error
        try:
            plan = parse_plan(answer, library, instruction, task=task, plan_id=plan_id, scene_objects=scene_objects,
                              limits=config.limits)
        except PlanValidationError as error:
            history.append(Attempt(answer, str(error)))
            messages = messages + [{"role": "assistant", "content": answer},
                                   {"role": "user", "content": REJECTION_TEMPLATE.format(errors=error)}]
            continue
        history.append(Attempt(answer))
        reasoning = extract_plan_json(answer).get("reasoning", "")
        return PlanResult(plan=plan, attempts=len(history), raw_answers=[a.raw_answer for a in history if a.raw_answer],
                          history=history, reasoning=reasoning if isinstance(reasoning, str) else "",
                          rejected_plans=len(history) - 1, infrastructure=_stats_delta(client, before))
    raise PlanningFailedError(f"no valid plan after {len(history)} attempt(s)", history, _stats_delta(client, before))
