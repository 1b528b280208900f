"""Transitions between plan steps: when a skill has ended, who judges it, and bounded replanning after a failure.

- **Time-out**: a learned skill runs until its env's own success / failure condition (the predicate it was
  trained with) or ``transitions.timeout_steps[skill]`` control steps (config/executor.yaml; null: the skill
  env's training ``max_steps``).
- **Judge** (``transitions.vlm_judge``, default off): when a skill's run ends, a :class:`TransitionJudge` gives
  the verdict. :class:`PredicateJudge` is the predicate itself (the offline default, and what the grounded /
  keyword / smollm2 backends get, none of which can look at an image). :class:`VLMTransitionJudge` asks an
  OpenAI-compatible VLM a yes/no question with the current RGB image, through the client's retry loop; an
  answer that is not a clear yes/no is asked again (up to ``max_plan_attempts``), and an endpoint that fails
  or never answers clearly leaves the predicate's verdict standing (counted in ``stats``).
- **Replanning** (``transitions.max_replans``): after a failed step (not a protective stop, which needs an
  operator) the executor asks a :data:`Replanner` for a new plan with the failure (skill, reason) and the
  current scene, and continues with it, at most ``max_replans`` times per episode.
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from msgs_py.semantic import SkillPlan, SkillStep

JUDGE_PROMPT = ("You are checking one step of a robot manipulation plan from the camera image. The step was: "
                "{skill} with parameters {params}{description}. Has this step been completed successfully in the "
                "image? Answer with one word: yes or no.")


@dataclasses.dataclass(frozen=True)
class TransitionConfig:
    timeout_steps: dict[str, int | None]  # per learned skill; None: the skill env's max_steps
    vlm_judge: bool
    max_replans: int


DEFAULT_TRANSITIONS = TransitionConfig({}, False, 1)


@dataclasses.dataclass
class Verdict:
    success: bool
    judged_by: str          # "predicate" or "vlm"
    predicate: bool         # what the skill env's own condition said
    detail: str = ""


class TransitionJudge(Protocol):
    def judge(self, step: SkillStep, predicate_success: bool, world: Any) -> Verdict: ...


class PredicateJudge:
    """The skill env's own success condition is the transition (no image, no network)."""

    stats: dict[str, int]

    def __init__(self) -> None:
        self.stats = {}

    def judge(self, step: SkillStep, predicate_success: bool, world: Any) -> Verdict:
        return Verdict(predicate_success, "predicate", predicate_success)


def parse_yes_no(answer: str) -> bool | None:
    """True / False for a clear yes / no answer (also ``{"done": true}`` JSON, after <think> blocks); else None."""
    from vtdp_ros.planner.plan_validation import strip_thinking

    text = strip_thinking(answer).strip()
    try:
        data = json.loads(text)
    except ValueError:
        data = None
    if isinstance(data, dict):
        for key in ("done", "completed", "success", "answer"):
            value = data.get(key)
            if isinstance(value, bool):
                return value
            if isinstance(value, str):
                text = value
                break
    words = re.findall(r"[a-z]+", text.lower())
    verdicts = {w for w in words if w in ("yes", "no")}
    return None if len(verdicts) != 1 else verdicts == {"yes"}


class VLMTransitionJudge:
    """Asks a VLM (ChatCompletionsClient-like ``complete(messages)``) whether the step is done, with the image."""

    def __init__(self, client: Any, render: Callable[[Any], np.ndarray], attempts: int = 3) -> None:
        if attempts < 1:
            raise ValueError(f"attempts must be >= 1, got {attempts}")
        self.client, self.render, self.attempts = client, render, attempts
        self.stats: dict[str, int] = {}

    def _count(self, key: str) -> None:
        self.stats[key] = self.stats.get(key, 0) + 1

    def judge(self, step: SkillStep, predicate_success: bool, world: Any) -> Verdict:
        from vtdp_ros.planner.knowledge_base import encode_png_data_url
        from vtdp_ros.planner.vlm_client import VLMError

        description = f" ({step.description})" if step.description else ""
        question = JUDGE_PROMPT.format(skill=step.skill, params=json.dumps(step.params, sort_keys=True),
                                       description=description)
        messages = [{"role": "user", "content": [
            {"type": "text", "text": question},
            {"type": "image_url", "image_url": {"url": encode_png_data_url(self.render(world))}}]}]
        for _ in range(self.attempts):
            try:
                answer = self.client.complete(messages)
            except VLMError as error:  # retried inside the client already: the predicate stands
                self._count("judge_infrastructure_errors")
                return Verdict(predicate_success, "predicate", predicate_success, f"VLM judge failed: {error}")
            verdict = parse_yes_no(answer)
            if verdict is not None:
                self._count("judge_answers")
                return Verdict(verdict, "vlm", predicate_success, answer[:200])
            self._count("judge_unclear_answers")
            messages = messages + [{"role": "assistant", "content": answer},
                                   {"role": "user", "content": "Answer with exactly one word: yes or no."}]
        return Verdict(predicate_success, "predicate", predicate_success,
                       f"no clear yes/no after {self.attempts} attempt(s)")


@dataclasses.dataclass
class ReplanRequest:
    """What the planner is told after a failed step."""

    plan: SkillPlan         # the plan that failed
    step_index: int
    skill: str
    reason: str             # the step's outcome (timeout, dropped, knocked_away, unreachable, ...)
    replan: int             # 1 for the first replanning of the episode

    def describe(self) -> str:
        return (f"The previous plan failed at step {self.step_index + 1} ({self.skill}): {self.reason}. "
                "Plan again from the current scene shown in the image.")


Replanner = Callable[[ReplanRequest, Any], SkillPlan]  # (request, world) -> a validated new plan


class ReplanningFailed(RuntimeError):
    """The replanner gave no plan; the episode ends with the original failure."""


def planner_replanner(instruction: str, client: Any, library: Any, vask_config: Any, task: str,
                      render: Callable[[Any], np.ndarray], tell_failure: bool) -> Replanner:
    """A Replanner over VASK ``plan_task`` (validation and retries as for the first plan).

    ``tell_failure``: add the failure to the instruction (an endpoint VLM reads it with the new image); the
    offline planners (grounded / keyword / smollm2) get the instruction as it was, since they ground its
    clauses against the scene and do not read a narrative, so they plan again from the instruction.
    """
    from vtdp_ros.planner.vask import PlanningFailedError, UnplannableInstructionError, plan_task

    def replan(request: ReplanRequest, world: Any) -> SkillPlan:
        text = f"{instruction}\n{request.describe()}" if tell_failure else instruction
        try:
            result = plan_task(text, render(world), client, library, vask_config, task=task,
                               plan_id=f"{request.plan.plan_id}-replan{request.replan}")
        except (PlanningFailedError, UnplannableInstructionError) as error:
            raise ReplanningFailed(str(error)) from error
        return result.plan

    return replan


def transition_hooks(backend: Any, instruction: str, library: Any, task: str, transitions: TransitionConfig,
                     render: Callable[[Any], np.ndarray]) -> tuple[Replanner | None, TransitionJudge]:
    """The replanner and judge a CLI run gets from its planner backend (vtdp_ros.planner.backends.PlannerBackend):
    replanning through the same backend when ``max_replans`` > 0 (the failure told only to a VLM endpoint); the
    VLM judge only when ``vlm_judge`` is on and the backend is an endpoint VLM, else the predicate."""
    replanner = (planner_replanner(instruction, backend.client, library, backend.config, task, render,
                                   tell_failure=bool(backend.is_vlm)) if transitions.max_replans > 0 else None)
    judge: TransitionJudge = PredicateJudge()
    if transitions.vlm_judge and backend.is_vlm:
        from vtdp_ros.planner.vlm_client import ChatCompletionsClient

        judge = VLMTransitionJudge(ChatCompletionsClient.from_endpoint(backend.config.vlm), render,
                                   backend.config.vlm.max_plan_attempts)
    return replanner, judge
