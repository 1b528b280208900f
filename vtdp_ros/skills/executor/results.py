"""What an execution reports: per-step records, the episode result, the observer hooks."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from msgs_py.semantic import SkillStep
from sim_bridge.contacts import ForceStatistics


@dataclasses.dataclass
class StepRecord:
    index: int                     # plan step index (a helper carries the index of the step it serves)
    skill: str
    kind: str                      # "learned (SAC)", "primitive", "scripted helper"
    outcome: str  # success | timeout | dropped | knocked_away | unreachable | protective_stop | not_run
    steps: int = 0
    target_object: str | None = None
    goal: dict[str, Any] = dataclasses.field(default_factory=dict)
    segments: int = 1
    contact_forces_n: dict[str, list[float]] = dataclasses.field(default_factory=dict)
    hand_forces: ForceStatistics = dataclasses.field(default_factory=ForceStatistics)  # whole hand
    plan_attempt: int = 0          # 0: the first plan; k: the k-th replanned one
    judged_by: str | None = None   # "predicate" / "vlm" for a learned skill's transition (None: not judged)

    @property
    def scripted(self) -> bool:
        return self.kind == "scripted helper"

    def to_dict(self) -> dict[str, Any]:
        forces = {pad: {"contact_steps": len(v), "mean_n": round(float(np.mean(v)), 4) if v else None,
                        "max_n": round(float(np.max(v)), 4) if v else None}
                  for pad, v in self.contact_forces_n.items()}
        return {"index": self.index, "skill": self.skill, "kind": self.kind, "scripted": self.scripted,
                "outcome": self.outcome, "steps": self.steps, "segments": self.segments,
                "target_object": self.target_object, "goal": _jsonable(self.goal), "contact_forces_n": forces,
                "mean_hand_force_n": round(self.hand_forces.mean_hand_force_n, 4),
                "max_hand_force_n": round(self.hand_forces.max_hand_force_n, 4),
                "plan_attempt": self.plan_attempt, "judged_by": self.judged_by}


class ExecutionObserver:
    """Hooks into one execution (e.g. the demo recorder); every method is an optional no-op.

    ``before_control_step`` sees every command about to go to the world (skills, the Open primitive, the
    scripted approach and the settle steps alike), so an observer records exactly what the world executes.
    """

    def before_control_step(self, action: np.ndarray) -> None:
        """A 7-D command is about to be executed."""

    def skill_started(self, index: int, step: SkillStep) -> None:
        """Plan step ``index`` starts."""

    def skill_finished(self, index: int, step: SkillStep, records: list[StepRecord]) -> None:
        """Plan step ``index`` ended; ``records`` hold its outcome(s) (the scripted helper first, if any)."""

    def skill_aborted(self, index: int, step: SkillStep, error: BaseException) -> None:
        """Plan step ``index`` raised ``error`` (which then propagates)."""

    def plan_started(self, plan: Any, replan: int) -> None:
        """A replanned ``plan`` (``replan`` = 1, 2, ...) takes over after a failed step; step indices restart."""


@dataclasses.dataclass
class EpisodeResult:
    task: str
    plan_id: str
    records: list[StepRecord]
    task_success: bool
    control_steps: int             # every command of the plan's execution (learned, primitive and scripted)
    scripted_steps: int            # the scripted helpers' share of control_steps
    settle_steps: int              # hold steps after the plan, before the task was judged
    failure: str | None            # why the task did not succeed (None when it did)
    step_failure: str | None = None  # the first step that did not succeed (execution stopped there)
    protective_stop: dict[str, Any] | None = None  # the world's protective-stop event, when one tripped
    replans: int = 0               # plans asked for after failed steps (transitions.max_replans bounds it)
    plan_ids: list[str] = dataclasses.field(default_factory=list)  # every plan executed, in order
    replan_errors: list[str] = dataclasses.field(default_factory=list)  # replanning requests that gave no plan

    @property
    def learned_steps(self) -> int:
        return sum(r.steps for r in self.records if r.kind == "learned (SAC)")

    @property
    def primitive_steps(self) -> int:
        return sum(r.steps for r in self.records if r.kind == "primitive")

    def hand_forces(self) -> ForceStatistics:
        """Whole-hand force statistics over the whole execution (sim_bridge.contacts)."""
        stats = ForceStatistics()
        for record in self.records:
            stats.extend(record.hand_forces)
        return stats

    def contact_forces_n(self) -> list[float]:
        """Both pads' normal forces over the contact periods of the whole execution."""
        return [f for record in self.records for values in record.contact_forces_n.values() for f in values]

    def to_dict(self) -> dict[str, Any]:
        forces = self.contact_forces_n()
        return {"task": self.task, "plan_id": self.plan_id, "task_success": self.task_success,
                "failure": self.failure, "step_failure": self.step_failure, "control_steps": self.control_steps,
                "scripted_steps": self.scripted_steps,
                "learned_steps": self.learned_steps, "primitive_steps": self.primitive_steps,
                "settle_steps": self.settle_steps,
                "mean_contact_force_n": round(float(np.mean(forces)), 4) if forces else None,
                "mean_hand_force_n": round(self.hand_forces().mean_hand_force_n, 4),
                "max_hand_force_n": round(self.hand_forces().max_hand_force_n, 4),
                "protective_stop": self.protective_stop, "replans": self.replans, "plan_ids": self.plan_ids,
                "replan_errors": self.replan_errors,
                # per contact step, for the long-horizon force distributions (`vtdp skills report --vask-episodes`)
                "contact_force_samples_n": [round(float(f), 3) for f in forces],
                "hand_force_samples_n": [round(float(f), 3) for f in self.hand_forces().contact_step_means_n],
                "steps": [r.to_dict() for r in self.records]}


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return [round(float(v), 5) for v in value]
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return round(float(value), 5)
    return value


def _yaw_of(pose: np.ndarray) -> float:
    return float(math.atan2(pose[1, 0], pose[0, 0]))

