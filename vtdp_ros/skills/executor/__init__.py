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

The package, by concern: ``config`` (config/executor.yaml), ``targets`` (scene objects as the skill envs see
them, skill envs bound to the world), ``plan`` (the execution loop: PlanExecutor), ``runners`` (learned
skills and their transitions), ``primitives`` (Open, the scripted approach),
``transitions`` (time-outs, the transition judge, bounded replanning), ``metering`` (steps and forces
per plan step), ``results`` (records, episode result, observer hooks), ``statistics`` (a run's figures).
Every public name stays importable from ``vtdp_ros.skills.executor``.
"""

from __future__ import annotations

from vtdp_ros.skills.executor.config import (
    APPROACH,
    GRASP_KINDS,
    KINDS,
    LEARNED_SKILLS,
    MOVE_TARGET_KINDS,
    PRIMITIVES,
    ExecutorConfig,
    ObjectBinding,
    PlanBindingError,
    load_executor_config,
)
from vtdp_ros.skills.executor.metering import StepMeter
from vtdp_ros.skills.executor.plan import PlanExecutor
from vtdp_ros.skills.executor.results import EpisodeResult, ExecutionObserver, StepRecord
from vtdp_ros.skills.executor.statistics import summarize
from vtdp_ros.skills.executor.targets import Binder, CupTarget, LidHandleTarget, bound_skill_env
from vtdp_ros.skills.executor.transitions import (
    PredicateJudge,
    Replanner,
    ReplanningFailed,
    ReplanRequest,
    TransitionConfig,
    TransitionJudge,
    Verdict,
    VLMTransitionJudge,
    planner_replanner,
)

__all__ = [
    "APPROACH", "GRASP_KINDS", "KINDS", "LEARNED_SKILLS", "MOVE_TARGET_KINDS", "PRIMITIVES", "Binder", "CupTarget",
    "EpisodeResult", "ExecutionObserver", "ExecutorConfig", "LidHandleTarget", "ObjectBinding", "PlanBindingError",
    "PlanExecutor", "PredicateJudge", "ReplanRequest", "Replanner", "ReplanningFailed", "StepMeter", "StepRecord",
    "TransitionConfig", "TransitionJudge", "VLMTransitionJudge", "Verdict", "bound_skill_env", "load_executor_config",
    "planner_replanner", "summarize",
]
