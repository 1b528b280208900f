"""oracle_demos: demonstrations from the privileged scripted reference (sim_bridge.tasks.reference), recorded
and filtered exactly like the VASK demos, as the stand-in for the paper's human-demonstration baseline.

This is a data source, not a model: the oracle_demos method is VT-DP trained on these bags. The reference
reads simulator ground truth, which is why it is only ever a labelled baseline, never the product's demos.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from msgs_py.semantic import SkillPlan, SkillStep
from vtdp_ros.skills.executor import EpisodeResult, StepRecord

ORACLE_SKILL = "reference"


def oracle_plan(task: Any) -> SkillPlan:
    return SkillPlan(f"oracle-{task.name}", task.instruction, [SkillStep(ORACLE_SKILL, {})], task=task.name)


class ReferenceExecutor:
    """Runs the task's reference script on the already reset scene, showing every command to the observer
    (the demo recorder) before the world executes it; returns an EpisodeResult like PlanExecutor's."""

    def __init__(self, world: Any, settle_steps: int = 20) -> None:
        self.world = world
        self.settle_steps = settle_steps

    def execute(self, plan: SkillPlan, observer: Any = None) -> EpisodeResult:
        from sim_bridge.contacts import ForceStatistics
        from sim_bridge.tasks.reference import SOLVERS, BudgetExceeded, Servo

        world, task = self.world, self.world.task
        hand = ForceStatistics()
        original = world.step

        def observed_step(action: np.ndarray) -> Any:
            if observer is not None:
                observer.before_control_step(np.asarray(action, float))
            result = original(action)
            hand.add(world.last_contacts)
            return result

        servo = Servo(world, task.max_steps)
        step = plan.steps[0]
        if observer is not None:
            observer.skill_started(0, step)
        world.step = observed_step  # instance attribute: only this episode's commands are observed
        failure = None
        try:
            SOLVERS[task.name](task, servo)
            for _ in range(self.settle_steps):
                if task.success():
                    break
                servo.step(None)
        except BudgetExceeded as error:
            failure = f"budget: {error}"
        finally:
            del world.step
        stop = world.protective_stop_event
        success = bool(task.success()) and stop is None
        if not success and failure is None:
            failure = "protective_stop" if stop is not None else "task_not_solved"
        record = StepRecord(0, ORACLE_SKILL, "scripted reference (privileged)", "success" if success else "timeout",
                            servo.steps, hand_forces=hand)
        if observer is not None:
            observer.skill_finished(0, step, [record])
        return EpisodeResult(task.name, plan.plan_id, [record], success, servo.steps, servo.steps, 0, failure,
                             None if success else ORACLE_SKILL,
                             protective_stop=stop.to_dict() if stop is not None else None)


def generate_oracle_demos(task: str, episodes: int, seed: int, out: Path, progress: Any = iter,
                          force_filter: bool = False) -> dict[str, Any]:
    """Record reference demos into ``out`` (manifest.json as vtdp datagen writes it). Kept: the successful ones;
    the contact-force filter of the VASK demos applies only with ``force_filter`` (human demonstrations, which
    these stand in for, are not force-filtered either)."""
    import dataclasses

    from vtdp_ros.datagen.generate import generate
    from vtdp_ros.datagen.recording import load_datagen_config

    config = load_datagen_config()
    if not force_filter:
        config = dataclasses.replace(config, max_mean_contact_force_n=None, max_peak_contact_force_n=None,
                                     max_mean_hand_force_n=None, max_peak_hand_force_n=None)
    return generate(task, episodes, seed, Path(out), lambda world, s: oracle_plan(world.task), config,
                    ReferenceExecutor, progress)
