"""The plan execution loop: bind a SkillPlan to the scene, run its steps, judge the task."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from msgs_py.semantic import SkillPlan, SkillStep
from sim_bridge.config import config_dir, load_yaml
from sim_bridge.skill_envs.base import SkillConfig, load_skill_config
from vtdp_ros.skills.checkpoints import load_policy
from vtdp_ros.skills.executor.config import (
    GRASP_KINDS,
    LEARNED_SKILLS,
    MOVE_TARGET_KINDS,
    PRIMITIVES,
    ExecutorConfig,
    ObjectBinding,
    PlanBindingError,
    load_executor_config,
)
from vtdp_ros.skills.executor.metering import StepMeter
from vtdp_ros.skills.executor.primitives import PrimitiveRunners
from vtdp_ros.skills.executor.results import EpisodeResult, ExecutionObserver, StepRecord
from vtdp_ros.skills.executor.runners import SkillRunners
from vtdp_ros.skills.executor.targets import CupTarget, LidHandleTarget
from vtdp_ros.skills.executor.transitions import (
    PredicateJudge,
    Replanner,
    ReplanningFailed,
    ReplanRequest,
    TransitionJudge,
)


class PlanExecutor(SkillRunners, PrimitiveRunners):
    """Executes SkillPlans in ``world`` (a SimWorld whose ``task`` is built) with the trained policies."""

    def __init__(self, world: Any, task: Any | None = None, config: ExecutorConfig | None = None,
                 models_dir: Path | None = None) -> None:
        self.world = world
        self.task = task if task is not None else getattr(world, "task", None)
        if self.task is None:
            raise ValueError("PlanExecutor needs a world with a built task (world.reset(task=..., seed=...))")
        self.config = config or load_executor_config()
        self.models_dir = models_dir
        self._policies: dict[str, Any] = {}
        self._skill_configs: dict[str, SkillConfig] = {}
        self.held: Any = None
        # defaults for execute(): a caller that only gets the executor (datagen's factory) sets them here
        self.replanner: Replanner | None = None
        self.judge: TransitionJudge | None = None

    # ---- binding ----
    def scene_objects(self) -> dict[str, ObjectBinding]:
        if self.task.name not in self.config.objects:
            raise PlanBindingError(f"executor.yaml has no objects for task {self.task.name!r}")
        return self.config.objects[self.task.name]

    def resolve(self, name: Any, kinds: tuple[str, ...], where: str) -> tuple[str, Any, str]:
        """(name, the task's body object, kind) for a plan's target_object; PlanBindingError naming it."""
        objects = self.scene_objects()
        if not isinstance(name, str) or name not in objects:
            raise PlanBindingError(f"{where}: target_object {name!r} is not an object of task {self.task.name} "
                                   f"(scene objects: {', '.join(sorted(objects))})")
        binding = objects[name]
        if binding.kind not in kinds:
            raise PlanBindingError(f"{where}: target_object {name!r} is a {binding.kind}, which this skill cannot "
                                   f"take (it takes: {', '.join(kinds)})")
        body = getattr(self.task, binding.attribute, None)
        if body is None:
            raise PlanBindingError(f"{where}: task {self.task.name} has no attribute {binding.attribute!r} "
                                   f"for object {name!r} (config/executor.yaml)")
        if binding.kind == "cup":
            body = CupTarget(body)
        elif binding.kind == "lid_handle":
            body = LidHandleTarget(body)
        return name, body, binding.kind

    def _default_of_kind(self, kind: str, where: str) -> str:
        names = [n for n, b in self.scene_objects().items() if b.kind == kind]
        if len(names) != 1:
            raise PlanBindingError(f"{where}: no target_object given and the task has {len(names)} objects of kind "
                                   f"{kind!r}")
        return names[0]

    def binding_problem(self, plan: SkillPlan) -> str | None:
        """None when ``plan`` binds to this scene, else the PlanBindingError's message. A schema-valid plan may
        still not bind (SmolLM2 planned open_lid in OS, which has no lid): the callers count it as an invalid
        plan (failure ``plan_unbindable``) instead of ending their run."""
        try:
            self.check_plan(plan)
        except PlanBindingError as error:
            return f"PlanBindingError: {error}"
        return None

    def check_plan(self, plan: SkillPlan) -> None:
        """Bind every step's objects and parameters without moving: PlanBindingError on the first problem."""
        for index, step in enumerate(plan.steps):
            where = f"plan step {index} ({step.skill})"
            params = step.params or {}
            if step.skill == "grasp":
                self.resolve(params.get("target_object"), GRASP_KINDS, where)
            elif step.skill == "horizontal_pull":
                name = params.get("target_object") or self._default_of_kind("drawer_handle", where)
                self.resolve(name, ("drawer_handle",), where)
                self._number(params, "opening_m", where)
            elif step.skill == "move":
                if "target_position_m" in params:
                    target = np.asarray(params["target_position_m"], dtype=float)
                    if target.shape != (3,) or not np.all(np.isfinite(target)):
                        raise PlanBindingError(f"{where}: target_position_m must be 3 finite numbers")
                else:
                    self.resolve(params.get("target_object"), MOVE_TARGET_KINDS, where)
            elif step.skill == "rotate":
                self._number(params, "angle_rad", where)
            elif step.skill == "open_lid":
                name = params.get("target_object") or self._default_of_kind("lid_handle", where)
                self.resolve(name, ("lid_handle",), where)
                self.lid_goal_rad(params, where)
            elif step.skill == "lateral_move":
                self._number(params, "heading_rad", where)
                self._number(params, "distance_m", where)
            elif step.skill not in PRIMITIVES:
                raise PlanBindingError(f"{where}: unknown skill {step.skill!r} (learned: {', '.join(LEARNED_SKILLS)}; "
                                       f"primitives: {', '.join(PRIMITIVES)})")

    def lid_goal_rad(self, params: dict[str, Any], where: str) -> float:
        """open_lid's goal: lid_angle_rad (default: the knowledge base's, config/skills.yaml), inside the hinge's
        range [0, lid_max_rad] of the task's box."""
        if "lid_angle_rad" in params:
            goal = self._number(params, "lid_angle_rad", where)
        else:
            from vtdp_ros.skills.library import load_skill_library

            goal = float(load_skill_library()["open_lid"].parameters["lid_angle_rad"]["default"])
        box = getattr(self.task, "box", None)
        top = float(box.spec.lid_max_rad) if box is not None else math.pi
        if not (math.isfinite(goal) and 0.0 <= goal <= top):
            raise PlanBindingError(f"{where}: lid_angle_rad {goal} is outside the hinge's range [0, {top}] rad")
        return goal

    @staticmethod
    def _number(params: dict[str, Any], key: str, where: str) -> float:
        if key not in params:
            raise PlanBindingError(f"{where}: missing parameter {key!r}")
        try:
            return float(params[key])
        except (TypeError, ValueError):
            raise PlanBindingError(f"{where}: parameter {key!r} must be a number, got {params[key]!r}") from None

    def skill_config(self, skill: str) -> SkillConfig:
        if skill not in self._skill_configs:
            self._skill_configs[skill] = load_skill_config(skill, self.config.force_penalty)
        return self._skill_configs[skill]

    def policy(self, skill: str) -> Any:
        """The trained SAC policy (CheckpointError naming the file when it is missing or corrupt)."""
        if skill not in self._policies:
            self._policies[skill] = load_policy(skill, self.config.force_penalty, self.models_dir)
        return self._policies[skill]

    # ---- execution ----
    def execute(self, plan: SkillPlan, observer: ExecutionObserver | None = None, replanner: Replanner | None = None,
                judge: TransitionJudge | None = None) -> EpisodeResult:
        """Run ``plan`` from the current scene state; the scene is judged by the task's own predicate.

        Each learned skill ends on its predicate or its time-out (transitions.timeout_steps); ``judge`` gives the
        verdict on that transition (default: the predicate). After a failed step, ``replanner`` (when given) is
        asked for a new plan, up to ``transitions.max_replans`` times, and execution continues with it.
        """
        observer = observer or ExecutionObserver()
        judge = judge or self.judge or PredicateJudge()
        replanner = replanner if replanner is not None else self.replanner
        self.check_plan(plan)
        self._load_policies(plan)
        threshold = float(load_yaml(config_dir() / "skill_training.yaml")["defaults"]["contact_threshold_n"])
        meter = StepMeter(self.world, threshold, observer.before_control_step)
        records: list[StepRecord] = []
        step_failure: str | None = None
        plan_ids = [plan.plan_id]
        replan_errors: list[str] = []
        replans = 0
        self.held = None
        try:
            while True:
                failed_at = self._run_plan(plan, replans, meter, observer, judge, records)
                step_failure = None if failed_at is None else f"{failed_at[1].skill}:{failed_at[1].outcome}"
                if (failed_at is None or replanner is None or replans >= self.config.transitions.max_replans
                        or self.world.protective_stop):
                    break
                request = ReplanRequest(plan, failed_at[0], failed_at[1].skill, failed_at[1].outcome, replans + 1)
                try:
                    new_plan = replanner(request, self.world)
                    self.check_plan(new_plan)
                    self._load_policies(new_plan)
                except (ReplanningFailed, PlanBindingError) as error:
                    replan_errors.append(f"replan {replans + 1}: {error}")
                    break
                replans += 1
                plan = new_plan
                plan_ids.append(plan.plan_id)
                observer.plan_started(plan, replans)
            control_steps = sum(r.steps for r in records)
            settle = 0
            success = self.task.success()
            while not success and settle < self.config.settle_steps and not self.world.protective_stop:
                self.world.hold()
                settle += 1
                success = self.task.success()
            meter.take()
        finally:
            meter.close()
        # The task's own predicate decides; an execution longer than the task's episode length would have
        # been cut off, so it does not count as a success.
        over_budget = control_steps > self.task.max_steps
        task_success = bool(success) and not over_budget
        stop = self.world.protective_stop_event
        if stop is not None:
            task_success = False  # a protective stop ends the episode (the cell needs an operator), whatever the scene
        failure = None
        if not task_success:
            failure = ("protective_stop" if stop is not None
                       else f"over_task_max_steps({self.task.max_steps})" if over_budget and success
                       else step_failure or "task_predicate_false")
        return EpisodeResult(self.task.name, plan_ids[0], records, task_success, control_steps,
                             sum(r.steps for r in records if r.scripted), settle, failure, step_failure,
                             None if stop is None else stop.to_dict(), replans, plan_ids, replan_errors)

    def _load_policies(self, plan: SkillPlan) -> None:
        for skill in sorted({s.skill for s in plan.steps} & set(LEARNED_SKILLS)):
            self.policy(skill)  # every checkpoint is loaded (or its error raised) before anything moves

    def _run_plan(self, plan: SkillPlan, attempt: int, meter: StepMeter, observer: ExecutionObserver,
                  judge: TransitionJudge, records: list[StepRecord]) -> tuple[int, StepRecord] | None:
        """Run the steps of one plan; (index, the failed record) at the first step that did not succeed."""
        for index, step in enumerate(plan.steps):
            observer.skill_started(index, step)
            try:
                new = self._run_step(index, step, meter)
            except Exception as error:
                observer.skill_aborted(index, step, error)
                raise
            self._judge(step, new, judge)
            for record in new:
                record.plan_attempt = attempt
            observer.skill_finished(index, step, new)
            records.extend(new)
            failed = next((r for r in new if r.outcome != "success"), None)
            if failed is not None:
                records.extend(StepRecord(i, s.skill, self._kind_of(s.skill), "not_run", plan_attempt=attempt)
                               for i, s in enumerate(plan.steps) if i > index)
                return index, failed
        return None

    def _judge(self, step: SkillStep, records: list[StepRecord], judge: TransitionJudge) -> None:
        """The judge's verdict on a learned skill that ended on its predicate or its time-out (a drop, a
        knock-away or a protective stop is a failure whatever an image shows)."""
        # the step's learned record: helpers come before it, a primitive may follow it (the pour dwell)
        learned = [r for r in records if r.kind == "learned (SAC)"]
        if not learned or learned[-1].outcome not in ("success", "timeout"):
            return
        record = learned[-1]
        verdict = judge.judge(step, record.outcome == "success", self.world)
        record.judged_by = verdict.judged_by
        if verdict.success and record.outcome == "timeout":
            record.outcome = "success"  # the judge saw it done although the predicate had not fired
        elif not verdict.success and record.outcome == "success":
            record.outcome = "judge_rejected"

    @staticmethod
    def _kind_of(skill: str) -> str:
        if skill in LEARNED_SKILLS:
            return "learned (SAC)"
        return "primitive" if skill in PRIMITIVES else "scripted helper"

