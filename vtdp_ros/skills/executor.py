"""The VASK plan executor (ROS-free core): run a SkillPlan in a task scene with the trained skill policies.

For each plan step the executor binds the skill to the live task world:

- the plan's ``target_object`` is resolved to the task's body through config/executor.yaml (planner scene
  object name -> Task attribute + kind);
- the skill's gymnasium env (sim_bridge/skill_envs) is constructed *on the task's world* without
  rebuilding it: a subclass (``rebuilds_scene = False``) has a ``_setup_scene`` that binds the env's
  object/goal attributes (``block``, ``block_start``, ``goal``, ``cabinet``, ...) to the task's bodies.
  The observation therefore comes from the env class's own ``_observation`` (the layout the policy was
  trained on), and the transition judgment is the env's own success / failure condition (``step``'s
  ``is_success`` / ``failed``) or its ``max_steps`` time-out;
- the trained SAC policy acts deterministically until one of those holds.

Learned skills: grasp, move, rotate, lateral_move, horizontal_pull (models/skills/<skill>/force_penalty).
Open is the primitive ``vtdp_ros.skills.library.open_primitive``. One non-learned helper motion is added
by the executor and recorded as such (kind "scripted helper", skill ``approach[scripted]``): the Cartesian
approach that puts the TCP where the grasp / horizontal-pull training episodes start (above the object;
at the handle). Goal choices, all run by the learned Move policy and visible in the step record
(``segments``): a long Move is split into waypoints (``move_max_segment_m``: rise first, then across);
a Move into a drawer / box ends with one more waypoint that lowers the object into it
(``lower_into_container_m``); over the bowl the carry height is kept.

Every command goes through ``SimWorld.step`` (the world's per-step clipping stays in force); the step
meter wraps that method on the world instance only to count steps and read the pads' normal forces.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from msgs_py.semantic import SkillPlan, SkillStep
from sim_bridge import validation as vd
from sim_bridge.config import config_dir, load_yaml
from sim_bridge.contacts import ForceStatistics
from sim_bridge.skill_envs import skill_env_classes
from sim_bridge.skill_envs.base import SkillConfig, SkillEnv, load_skill_config
from sim_bridge.transforms import tcp_down_rotation
from vtdp_ros.skills.checkpoints import load_policy
from vtdp_ros.skills.library import open_primitive

LEARNED_SKILLS = ("grasp", "move", "rotate", "lateral_move", "horizontal_pull")
PRIMITIVES = ("open",)
APPROACH = "approach[scripted]"
KINDS = ("rigid", "cup", "lid_handle", "drawer_handle", "platform", "drawer", "box", "bowl", "fixture")
GRASP_KINDS = ("rigid", "cup", "lid_handle")
MOVE_TARGET_KINDS = ("rigid", "platform", "drawer", "box", "bowl")


class PlanBindingError(ValueError):
    """A plan step cannot be bound to the scene (unknown object, wrong kind of object, missing parameter)."""


# ---- configuration -------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ObjectBinding:
    attribute: str
    kind: str


@dataclasses.dataclass(frozen=True)
class ExecutorConfig:
    force_penalty: bool
    deterministic: bool
    objects: dict[str, dict[str, ObjectBinding]]
    place_clearance_m: float
    bowl_clearance_m: float
    move_max_segment_m: float | None
    cup_symmetry_rad: float
    min_target_lift_m: float
    lower_into_container_m: float | None
    approach: dict[str, Any]
    settle_steps: int


def load_executor_config(path: Path | None = None) -> ExecutorConfig:
    """config/executor.yaml, every value checked (booleans only from YAML booleans, distances finite)."""
    path = Path(path) if path is not None else config_dir() / "executor.yaml"
    data = load_yaml(path)
    w = path.name
    get = vd.require_key
    objects: dict[str, dict[str, ObjectBinding]] = {}
    for task, entries in vd.mapping(get(data, "objects", w), f"{w}: objects").items():
        objects[task] = {}
        for name, entry in vd.mapping(entries, f"{w}: objects.{task}").items():
            at = f"{w}: objects.{task}.{name}"
            entry = vd.mapping(entry, at)
            vd.check_keys(entry, ("attribute", "kind"), at)
            objects[task][name] = ObjectBinding(vd.text(get(entry, "attribute", at), f"{at}.attribute"),
                                                vd.text(get(entry, "kind", at), f"{at}.kind", choices=KINDS))
    binding = vd.mapping(get(data, "binding", w), f"{w}: binding")
    policies = vd.mapping(get(data, "policies", w), f"{w}: policies")
    approach = vd.mapping(get(data, "scripted_approach", w), f"{w}: scripted_approach")
    b, a = f"{w}: binding", f"{w}: scripted_approach"
    for key in ("enabled", "align_yaw_to_handle"):
        if key in approach:
            vd.boolean(approach[key], f"{a}.{key}")
    for key in ("safe_height_m", "grasp_height_m", "gain", "tolerance_m", "tolerance_rad"):
        if key in approach:
            vd.number(approach[key], f"{a}.{key}", gt=0)
    if "max_steps_per_waypoint" in approach:
        vd.integer(approach["max_steps_per_waypoint"], f"{a}.max_steps_per_waypoint", gt=0)
    if "handle_offset_m" in approach:
        vd.number_list(approach["handle_offset_m"], f"{a}.handle_offset_m", length=3)
    return ExecutorConfig(
        force_penalty=vd.boolean(get(policies, "force_penalty", f"{w}: policies"), f"{w}: policies.force_penalty"),
        deterministic=vd.boolean(get(policies, "deterministic", f"{w}: policies"), f"{w}: policies.deterministic"),
        objects=objects,
        place_clearance_m=vd.number(get(binding, "place_clearance_m", b), f"{b}.place_clearance_m", ge=0),
        bowl_clearance_m=vd.number(get(binding, "bowl_clearance_m", b), f"{b}.bowl_clearance_m", ge=0),
        # null: one Move goal however far / no lowering into containers (documented ablations)
        move_max_segment_m=vd.number(binding.get("move_max_segment_m"), f"{b}.move_max_segment_m", gt=0,
                                    allow_none=True),
        cup_symmetry_rad=vd.number(get(binding, "cup_symmetry_rad", b), f"{b}.cup_symmetry_rad", gt=0),
        min_target_lift_m=vd.number(get(binding, "min_target_lift_m", b), f"{b}.min_target_lift_m", ge=0),
        lower_into_container_m=vd.number(binding.get("lower_into_container_m"), f"{b}.lower_into_container_m",
                                        ge=0, allow_none=True),
        approach=approach,
        settle_steps=vd.integer(get(data, "settle_steps", w), f"{w}: settle_steps", ge=0))


# ---- scene objects as the skill envs see them ------------------------------------------------------------
class CupTarget:
    """The PB cup as a 'block' for the skill envs: centre at half height on its axis, bounding-box size."""

    def __init__(self, cup: Any) -> None:
        self.cup = cup
        outer = cup.spec.inner_radius_m + cup.spec.wall_m
        self.size_m = (2 * outer, 2 * outer, cup.spec.height_m)
        self.body_id = cup.cup_id

    def pose(self, world: Any) -> np.ndarray:
        pose = self.cup.pose(world).copy()
        pose[:3, 3] += pose[:3, 2] * self.cup.spec.height_m / 2
        return pose

    def position(self, world: Any) -> np.ndarray:
        return self.pose(world)[:3, 3]

    def bottom_z_m(self, world: Any) -> float:
        pose = self.pose(world)
        axis_z = abs(pose[2, 2])
        radius = self.size_m[0] / 2
        return float(pose[2, 3] - axis_z * self.cup.spec.height_m / 2 - radius * math.sqrt(max(0.0, 1 - axis_z ** 2)))


class LidHandleTarget:
    """The OP lid knob (a link fixed to the lid) as a 'block': its link pose, its size; velocity is the box's
    base velocity (zero: the box is fixed), as the grasp observation reads the body's base velocity."""

    def __init__(self, box: Any) -> None:
        self.box = box
        self.size_m = tuple(box.spec.handle_size_m)
        self.body_id = box.body_id

    def pose(self, world: Any) -> np.ndarray:
        return self.box.handle_pose(world)

    def position(self, world: Any) -> np.ndarray:
        return self.pose(world)[:3, 3]

    def bottom_z_m(self, world: Any) -> float:
        return float(self.position(world)[2] - self.size_m[2] / 2)


# ---- skill envs bound to the task's world -----------------------------------------------------------------
Binder = Callable[[SkillEnv], None]


def bound_skill_env(skill: str, world: Any, binder: Binder, config: SkillConfig | None = None,
                    yaw_period_rad: float = math.pi / 2) -> SkillEnv:
    """The skill's env class on an existing world: `reset` binds (``binder(env)``) instead of rebuilding.

    The subclass keeps the world (``rebuilds_scene = False``) and its ``_setup_scene`` is the binder
    (SkillEnv.__init__ resets once, which is where the binding happens); for grasp it also sets the
    object's yaw symmetry.
    """
    classes = skill_env_classes()
    if skill not in classes:
        raise ValueError(f"unknown learned skill {skill!r}; learned skills: {sorted(classes)}")
    base = classes[skill]

    class Bound(base):  # type: ignore[misc, valid-type]
        rebuilds_scene = False

        def __init__(self) -> None:
            self._binder = binder
            self.yaw_symmetry_rad = yaw_period_rad  # read by GraspEnv only (the cup: 30 deg)
            super().__init__(force_penalty=(config.force_penalty if config else True), world=world, config=config)

        def _setup_scene(self, options: dict) -> None:
            self._binder(self)

    Bound.__name__ = f"Bound{base.__name__}"
    return Bound()


# ---- measuring ------------------------------------------------------------------------------------------
class StepMeter:
    """Counts control steps and collects per-pad normal forces while a pad is in contact.

    It wraps ``world.step`` on this world instance (the original method still runs, clipping included);
    ``close`` restores it. ``before_step(action)`` runs before every control step (the observer hook).
    """

    def __init__(self, world: Any, contact_threshold_n: float,
                 before_step: Callable[[np.ndarray], None] | None = None) -> None:
        self.world = world
        self.threshold_n = contact_threshold_n
        self.pads = list(world.robot.pad_names)
        self.before_step = before_step
        self._original = world.step
        world.step = self._step
        self.take()

    def _step(self, action: np.ndarray) -> Any:
        if self.before_step is not None:
            self.before_step(np.asarray(action, float))
        result = self._original(action)
        self.steps += 1
        self.hand.add(result.contacts)  # whole-hand forces (sim_bridge.contacts), every control step
        forces = self.world.tactile.read_forces()
        for pad in self.pads:
            normal_n = float(forces[pad][0])
            if normal_n > self.threshold_n:
                self.forces[pad].append(normal_n)
        return result

    def take(self) -> tuple[int, dict[str, list[float]]]:
        """(steps, {pad: contact normal forces}) since the last take; starts a new count.

        The whole-hand force statistics of the same steps are left in ``taken_hand``.
        """
        taken = (getattr(self, "steps", 0), getattr(self, "forces", {pad: [] for pad in self.pads}))
        self.taken_hand = getattr(self, "hand", ForceStatistics())
        self.steps, self.forces, self.hand = 0, {pad: [] for pad in self.pads}, ForceStatistics()
        return taken

    def close(self) -> None:
        if self.world.__dict__.get("step") == self._step:
            del self.world.step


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
                "max_hand_force_n": round(self.hand_forces.max_hand_force_n, 4)}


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
                "protective_stop": self.protective_stop,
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


# ---- the executor ---------------------------------------------------------------------------------------
class PlanExecutor:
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
            elif step.skill == "lateral_move":
                self._number(params, "heading_rad", where)
                self._number(params, "distance_m", where)
            elif step.skill not in PRIMITIVES:
                raise PlanBindingError(f"{where}: unknown skill {step.skill!r} (learned: {', '.join(LEARNED_SKILLS)}; "
                                       f"primitives: {', '.join(PRIMITIVES)})")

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
    def execute(self, plan: SkillPlan, observer: ExecutionObserver | None = None) -> EpisodeResult:
        """Run ``plan`` from the current scene state; the scene is judged by the task's own predicate."""
        observer = observer or ExecutionObserver()
        self.check_plan(plan)
        for skill in sorted({s.skill for s in plan.steps} & set(LEARNED_SKILLS)):
            self.policy(skill)  # every checkpoint is loaded (or its error raised) before anything moves
        threshold = float(load_yaml(config_dir() / "skill_training.yaml")["defaults"]["contact_threshold_n"])
        meter = StepMeter(self.world, threshold, observer.before_control_step)
        records: list[StepRecord] = []
        step_failure: str | None = None
        self.held = None
        try:
            for index, step in enumerate(plan.steps):
                observer.skill_started(index, step)
                try:
                    new = self._run_step(index, step, meter)
                except Exception as error:
                    observer.skill_aborted(index, step, error)
                    raise
                observer.skill_finished(index, step, new)
                records.extend(new)
                failed = next((r for r in new if r.outcome != "success"), None)
                if failed is not None:
                    step_failure = f"{failed.skill}:{failed.outcome}"
                    records.extend(StepRecord(i, s.skill, self._kind_of(s.skill), "not_run")
                                   for i, s in enumerate(plan.steps) if i > index)
                    break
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
        return EpisodeResult(self.task.name, plan.plan_id, records, task_success, control_steps,
                             sum(r.steps for r in records if r.scripted), settle, failure, step_failure,
                             None if stop is None else stop.to_dict())

    @staticmethod
    def _kind_of(skill: str) -> str:
        if skill in LEARNED_SKILLS:
            return "learned (SAC)"
        return "primitive" if skill in PRIMITIVES else "scripted helper"

    def _run_step(self, index: int, step: SkillStep, meter: StepMeter) -> list[StepRecord]:
        params = dict(step.params or {})
        where = f"plan step {index} ({step.skill})"
        if step.skill == "open":
            open_primitive(self.world, float(params.get("retreat_m", 0.05)))
            self.held = None
            steps, forces = meter.take()
            outcome = "protective_stop" if self.world.protective_stop else "success"
            return [StepRecord(index, "open", "primitive", outcome, steps, contact_forces_n=forces,
                               hand_forces=meter.taken_hand)]
        if step.skill == "grasp":
            name, target, kind = self.resolve(params["target_object"], GRASP_KINDS, where)
            approach = self._approach(index, name, target.position(self.world)
                                      + np.array([0, 0, float(self.config.approach["grasp_height_m"])]), 0.0, meter)
            helpers = [approach] if approach is not None else []
            if approach is not None and approach.outcome != "success":
                return helpers
            period = self.config.cup_symmetry_rad if kind == "cup" else math.pi / 2
            lift = float(params.get("target_lift_m", self.skill_config("grasp").extra["target_lift_m"]))
            lift = max(lift, self.config.min_target_lift_m)  # the grasp env's height reward divides by it

            def bind(env: SkillEnv) -> None:
                env.block = target
                env.block_start = target.position(env.world).copy()
                env.goal = {"target_lift_m": lift}

            record = self._run_policy(index, "grasp", bind, meter, name, {"target_lift_m": lift}, period)
            if record.outcome == "success":
                self.held = target
            return [*helpers, record]
        if step.skill == "horizontal_pull":
            name = params.get("target_object") or self._default_of_kind("drawer_handle", where)
            name, cabinet, _ = self.resolve(name, ("drawer_handle",), where)
            handle = cabinet.handle_pose(self.world)
            yaw = _yaw_of(cabinet.base_pose(self.world)) if self.config.approach["align_yaw_to_handle"] else 0.0
            # handle_offset_m is in the cabinet's frame (its front faces -x), as the pull env samples its starts
            offset = cabinet.base_pose(self.world)[:3, :3] @ np.asarray(self.config.approach["handle_offset_m"], float)
            approach = self._approach(index, name, handle[:3, 3] + offset, yaw, meter)
            helpers = [approach] if approach is not None else []
            if approach is not None and approach.outcome != "success":
                return helpers
            opening = float(params["opening_m"])

            def bind(env: SkillEnv) -> None:
                env.cabinet = cabinet
                env.goal = {"opening_m": opening}

            record = self._run_policy(index, "horizontal_pull", bind, meter, name, {"opening_m": opening})
            self.held = None  # clamping a fixed handle: nothing free is held
            return [*helpers, record]
        if self.held is None:
            return [StepRecord(index, step.skill, "learned (SAC)", "nothing_held")]
        held = self.held
        if step.skill == "move":
            return [self._move(index, params, held, meter, where)]
        if step.skill == "rotate":
            angle = float(params["angle_rad"])

            def bind(env: SkillEnv) -> None:
                env.block = held
                env.no_contact_steps = 0
                env.goal = {"angle_rad": angle}
                tcp = env.world.robot.tcp_matrix()
                env.axis_base = tcp[:3, 0].copy()
                env.object_rotation_start = held.pose(env.world)[:3, :3].copy()
                env.tcp_rotation_start = tcp[:3, :3].copy()

            return [self._run_policy(index, "rotate", bind, meter, None, {"angle_rad": angle})]
        if step.skill == "lateral_move":
            heading, distance = float(params["heading_rad"]), float(params["distance_m"])

            def bind(env: SkillEnv) -> None:
                env.block = held
                env.no_contact_steps = 0
                direction = np.array([math.cos(heading), math.sin(heading)])
                env.goal = {"target_xy_m": held.position(env.world)[:2] + direction * distance,
                            "direction": direction}

            return [self._run_policy(index, "lateral_move", bind, meter, None,
                                     {"heading_rad": heading, "distance_m": distance})]
        raise PlanBindingError(f"{where}: unknown skill {step.skill!r}")

    def _run_policy(self, index: int, skill: str, bind: Binder, meter: StepMeter, target_object: str | None,
                    goal: dict[str, Any], yaw_period_rad: float = math.pi / 2) -> StepRecord:
        """One learned skill until its own success / failure condition or its max_steps."""
        env = bound_skill_env(skill, self.world, bind, self.skill_config(skill), yaw_period_rad)
        model = self.policy(skill)
        meter.take()
        observation = env._observation()
        info: dict[str, Any] = {}
        terminated = truncated = False
        while not (terminated or truncated):
            action, _ = model.predict(observation, deterministic=self.config.deterministic)
            observation, _, terminated, truncated, info = env.step(action)
        if info.get("protective_stop") or self.world.protective_stop:
            outcome = "protective_stop"  # the plan is aborted there (execute stops at the first non-success)
        elif info.get("is_success"):
            outcome = "success"
        elif info.get("failed"):
            outcome = "knocked_away" if skill == "grasp" else "dropped"
        else:
            outcome = "timeout"
        steps, forces = meter.take()
        return StepRecord(index, skill, "learned (SAC)", outcome, steps, target_object, goal, 1, forces,
                          meter.taken_hand)

    def _move(self, index: int, params: dict[str, Any], held: Any, meter: StepMeter, where: str) -> StepRecord:
        name, body, kind = None, None, None
        if "target_position_m" in params:
            goal = np.asarray(params["target_position_m"], float)
        else:
            name, body, kind = self.resolve(params["target_object"], MOVE_TARGET_KINDS, where)
            goal = self.place_point(body, kind, held)
        start = held.position(self.world)
        waypoints = self.move_waypoints(start, goal)
        if name is not None and kind in ("drawer", "box") and self.config.lower_into_container_m is not None:
            # Below the rim, onto lower_into_container_m above the cavity floor, before Open releases it.
            floor = self.container_floor_z(body, kind)
            lowered = np.array([goal[0], goal[1], floor + self.config.lower_into_container_m
                                + float(start[2] - held.bottom_z_m(self.world))])
            if lowered[2] < goal[2]:
                waypoints.append(lowered)
        total_steps, forces = 0, {pad: [] for pad in self.world.robot.pad_names}
        hand = ForceStatistics()
        outcome = "success"
        for waypoint in waypoints:
            def bind(env: SkillEnv, point: np.ndarray = waypoint) -> None:
                env.block = held
                env.no_contact_steps = 0
                env.goal = {"target_position_m": point}

            record = self._run_policy(index, "move", bind, meter, name, {})
            total_steps += record.steps
            hand.extend(record.hand_forces)
            for pad, values in record.contact_forces_n.items():
                forces[pad].extend(values)
            if record.outcome != "success":
                outcome = record.outcome
                break
        return StepRecord(index, "move", "learned (SAC)", outcome, total_steps, name, {"target_position_m": goal},
                          len(waypoints), forces, hand)

    def move_waypoints(self, start: np.ndarray, goal: np.ndarray) -> list[np.ndarray]:
        """Up to the travel height first, then across, then to the goal; legs split at move_max_segment_m."""
        segment = self.config.move_max_segment_m
        if segment is None:
            return [goal]
        travel_z = max(start[2], goal[2])
        corners = [start, np.array([start[0], start[1], travel_z]), np.array([goal[0], goal[1], travel_z]), goal]
        points: list[np.ndarray] = []
        for a, b in zip(corners[:-1], corners[1:], strict=True):
            length = float(np.linalg.norm(b - a))
            if length < 1e-4:
                continue
            n = max(1, math.ceil(length / segment))
            points += [a + (b - a) * k / n for k in range(1, n + 1)]
        return points or [goal]

    def container_floor_z(self, body: Any, kind: str) -> float:
        if kind == "drawer":
            low, _ = body.drawer_inner_bounds_local_m()
            return float((body.drawer_pose(self.world) @ np.array([0.0, 0.0, low[2], 1.0]))[2])
        low, _ = body.inner_bounds_local_m()
        return float((body.base_pose(self.world) @ np.array([0.0, 0.0, low[2], 1.0]))[2])

    def place_point(self, body: Any, kind: str, held: Any) -> np.ndarray:
        """Where a Move to target_object puts the held object's centre: above the target's top / rim."""
        world, clearance = self.world, self.config.place_clearance_m
        held_position = held.position(world)
        half_height = float(held_position[2] - held.bottom_z_m(world))
        if kind in ("rigid", "platform"):
            xy = body.position(world)[:2]
            top = body.top_z_m(world)
        elif kind == "drawer":
            low, high = body.drawer_inner_bounds_local_m()
            front_local_x = -body.spec.outer_size_m[0] / 2 + body.opening_m(world)
            exposed_high = min(high[0], front_local_x)
            local = np.array([(low[0] + exposed_high) / 2, 0.0, high[2], 1.0])
            point = body.drawer_pose(world) @ local
            xy, top = point[:2], float(point[2])
        elif kind == "box":
            low, high = body.inner_bounds_local_m()
            point = body.base_pose(world) @ np.array([(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, high[2], 1.0])
            xy, top = point[:2], float(point[2])
        elif kind == "bowl":
            # Pouring works from any height above the rim; the Move policy was trained on goals level with
            # or above the held object only (goal_offset_z_m 0..0.10), so the carry height is not lowered.
            xy, top = body.position(world)[:2], body.rim_z_m(world)
            z = max(top + self.config.bowl_clearance_m + half_height, float(held_position[2]))
            return np.array([xy[0], xy[1], z])
        else:
            raise PlanBindingError(f"a {kind} is not a Move target")
        return np.array([xy[0], xy[1], top + clearance + half_height])

    def _approach(self, index: int, target_object: str, position: np.ndarray, yaw_rad: float,
                  meter: StepMeter) -> StepRecord | None:
        """Scripted helper (NOT a learned skill): Cartesian P-control of the TCP to a learned skill's start pose.

        Rise to safe_height_m, travel across, descend; TCP pointing down at ``yaw_rad``; gripper opened.
        Every command goes through world.step and its clipping.
        """
        cfg = self.config.approach
        meter.take()
        if not cfg["enabled"]:
            return None
        robot = self.world.robot
        current = robot.tcp_matrix()[:3, 3]
        safe = max(float(cfg["safe_height_m"]), float(current[2]))
        waypoints = [np.array([current[0], current[1], safe]), np.array([position[0], position[1], safe]),
                     np.asarray(position, float)]
        rotation = tcp_down_rotation(yaw_rad)
        control = self.world.config.robot.control
        outcome = "success"
        for waypoint in waypoints:
            reached = False
            for _ in range(int(cfg["max_steps_per_waypoint"])):
                tcp = robot.tcp_matrix()
                error = waypoint - tcp[:3, 3]
                rotation_error = Rotation.from_matrix(tcp[:3, :3].T @ rotation).as_rotvec()
                if np.linalg.norm(error) < cfg["tolerance_m"] and np.linalg.norm(rotation_error) < cfg["tolerance_rad"]:
                    reached = True
                    break
                command = np.zeros(7)
                command[:3] = tcp[:3, :3].T @ (float(cfg["gain"]) * error)
                command[3:6] = float(cfg["gain"]) * rotation_error
                command[6] = control.max_gripper_delta_m  # open (bounded by the gripper's width limit)
                self.world.step(command)
                if self.world.protective_stop:
                    break
            if self.world.protective_stop:
                outcome = "protective_stop"
                break
            if not reached:
                outcome = "unreachable"
                break
        steps, forces = meter.take()
        return StepRecord(index, APPROACH, "scripted helper", outcome, steps, target_object,
                          {"tcp_position_m": np.asarray(position, float), "tcp_yaw_rad": yaw_rad}, len(waypoints),
                          forces, meter.taken_hand)


# ---- a whole run: plan + execute, many episodes -------------------------------------------------------------
def summarize(task: str, episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """The run's figures from per-episode dicts {"planned": bool, "result": EpisodeResult | None, ...}."""
    n = len(episodes)
    planned = [e for e in episodes if e["planned"]]
    results = [e["result"] for e in planned if e["result"] is not None]
    successes = [r for r in results if r.task_success]
    forces = [f for r in results for f in r.contact_forces_n()]
    per_skill: dict[str, list[bool]] = {}
    for result in results:
        for record in result.records:
            if record.outcome != "not_run":
                per_skill.setdefault(record.skill, []).append(record.outcome == "success")
    failures: dict[str, int] = {}
    for episode in episodes:
        reason = episode.get("failure")
        if reason:
            failures[reason] = failures.get(reason, 0) + 1
    # The task predicate decides success; a later step may still have failed (e.g. PB's rotate back upright).
    late: dict[str, int] = {}
    for result in successes:
        if result.step_failure:
            late[result.step_failure] = late.get(result.step_failure, 0) + 1
    control = [r.control_steps for r in results]
    scripted = [r.scripted_steps for r in results]
    hand = ForceStatistics()
    for result in results:
        hand.extend(result.hand_forces())
    total_steps = sum(control)

    def share(steps: int) -> float:
        return round(steps / total_steps, 4) if total_steps else 0.0

    return {
        "task": task, "episodes": n,
        "plan_success_rate": round(len(planned) / n, 4) if n else 0.0,
        "task_success_rate": round(len(successes) / n, 4) if n else 0.0,
        "mean_success_path_length_steps": (round(float(np.mean([r.control_steps for r in successes])), 2)
                                           if successes else None),
        "mean_contact_force_n": round(float(np.mean(forces)), 4) if forces else None,
        # Whole hand (pads + fingers + gripper + wrist vs movable objects), contact periods of the control steps.
        "mean_hand_force_n": round(hand.mean_hand_force_n, 4) if hand.contact_step_means_n else None,
        "max_hand_force_n": round(hand.max_hand_force_n, 4),
        "protective_stops": sum(1 for r in results if r.protective_stop is not None),
        # Who produced the control steps (plan execution, settle steps excluded): learned policies, the
        # scripted approach helper, primitives (Open).
        "learned_step_share": share(sum(r.learned_steps for r in results)),
        "scripted_step_share": share(sum(scripted)),
        "primitive_step_share": share(sum(r.primitive_steps for r in results)),
        "skill_step_success": {k: round(float(np.mean(v)), 4) for k, v in sorted(per_skill.items())},
        "failures": dict(sorted(failures.items())),
        "step_failures_in_successful_episodes": dict(sorted(late.items())),
        "scripted_helpers": {"names": [APPROACH], "share_of_control_steps": (round(sum(scripted) / sum(control), 4)
                                                                            if sum(control) else 0.0),
                             "note": "approach[scripted] is a Cartesian P-controller into the learned skill's "
                                     "training start distribution (10-20 cm from the object / handle), not a "
                                     "learned skill"},
    }
