"""`vtdp vask plan`: plan a benchmark task with the VASK planner from its instruction and an RGB scene image.

Without ``--image`` the task's scene (task, seed) is reset in a fresh simulator and seen through the
simulated D415 with the textured TinyRenderer view (sim_bridge.tasks.render.render_view, the code path of
`vtdp tasks render --view d415`). ``--planner`` picks the backend (vtdp_ros.planner.backends): grounded
(the default, offline), smollm2 (offline local LLM), keyword (``--loopback``: the loopback keyword rule
table, a test fixture, not a VLM) or endpoint (an OpenAI-compatible VLM). No ROS is involved.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from vtdp_ros import arguments

TASKS = ["OS", "OP", "CP", "PB"]


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("vask", help="plan a task as a sequence of atomic skills with a VLM (VASK)")
    sub = parser.add_subparsers(dest="vask_command", required=True)
    plan = sub.add_parser("plan", help="plan a task from its instruction and the scene's RGB image")
    plan.add_argument("--task", required=True, choices=TASKS)
    plan.add_argument("--instruction", default="", help="default: the task's config instruction")
    plan.add_argument("--seed", type=arguments.seed, default=0, help="scene seed for the rendered image")
    plan.add_argument("--image", type=arguments.existing_file, default=None,
                      help="an RGB scene image (PNG) instead of the simulator")
    add_endpoint_arguments(plan)
    plan.add_argument("--json", action="store_true", help="print one JSON object")
    plan.set_defaults(func=_plan)

    run = sub.add_parser("run", help="plan a task with VASK and execute the plan with the trained skill policies")
    run.add_argument("--task", required=True, choices=TASKS)
    run.add_argument("--episodes", type=arguments.positive_int, default=1)
    run.add_argument("--seed", type=arguments.seed, default=0,
                     help="scene seed of the first episode (episode i: seed + i)")
    run.add_argument("--instruction", default="", help="default: the task's config instruction")
    add_endpoint_arguments(run)
    run.add_argument("--models-dir", type=arguments.existing_dir, default=None,
                     help="skill checkpoints (default: models/skills)")
    run.add_argument("--executor-config", type=arguments.existing_file, default=None,
                     help="executor binding config (default: config/executor.yaml); for ablations")
    run.add_argument("--no-force-penalty", action="store_true",
                     help="execute with the skills' no-F_p ablation checkpoints (default: the F_p skills)")
    run.add_argument("--episodes-out", type=arguments.output_file, default=None,
                     help="write every episode's step records (JSON)")
    run.add_argument("--mode", choices=("skills", "waypoints"), default="skills",
                     help="skills: the planned atomic skills (VASK); waypoints: the paper's 'VLM Planning' baseline, "
                          "end-effector waypoints + binary gripper commands run by a Cartesian controller "
                          "(vtdp_ros/planner/waypoints.py)")
    run.add_argument("--json", action="store_true", help="print one JSON object")
    run.set_defaults(func=_run)


def add_endpoint_arguments(parser: argparse.ArgumentParser) -> None:
    """--planner / --loopback / --base-url / --model / --api-key-env / --timeout-s, shared by every command that
    plans."""
    from vtdp_ros.planner.knowledge_base import PLANNERS

    parser.add_argument("--planner", choices=PLANNERS, default=None,
                        help="planner backend (default: config/vask.yaml planner, grounded: offline). grounded: "
                             "MiniLM grounding + search; smollm2: local SmolLM2-135M, constrained decoding; "
                             "keyword: the loopback rule-table fixture; endpoint: an OpenAI-compatible VLM")
    parser.add_argument("--loopback", action="store_true",
                        help="same as --planner keyword (the local keyword rule table, not a VLM)")
    parser.add_argument("--base-url", default=None,
                        help="VLM endpoint for --planner endpoint (default: config/vask.yaml vlm.base_url; "
                             "giving it implies --planner endpoint)")
    parser.add_argument("--model", default=None, help="model name at the endpoint (default: vlm.model)")
    parser.add_argument("--api-key-env", default=None,
                        help="environment variable holding the endpoint's API key (default: vlm.api_key_env)")
    parser.add_argument("--timeout-s", type=arguments.positive_float, default=None,
                        help="per-request timeout of the endpoint in seconds (default: vlm.timeout_s)")


def planner_name(args: argparse.Namespace, config: Any) -> str:
    """The backend the arguments ask for: --planner, else --loopback (keyword), else --base-url (endpoint),
    else config/vask.yaml's ``planner``."""
    chosen = getattr(args, "planner", None)
    if getattr(args, "loopback", False):
        if chosen not in (None, "keyword"):
            raise ValueError(f"--loopback means --planner keyword; it contradicts --planner {chosen}")
        return "keyword"
    if chosen:
        return chosen
    return "endpoint" if getattr(args, "base_url", None) else config.planner


@contextlib.contextmanager
def planner_backend(args: argparse.Namespace, config: Any, library: Any = None) -> Iterator[Any]:
    """The PlannerBackend (vtdp_ros.planner.backends) for the command's arguments, open for the block."""
    from vtdp_ros.planner.backends import open_planner
    from vtdp_ros.skills.library import load_skill_library

    with open_planner(planner_name(args, config), config, library or load_skill_library(),
                      **endpoint_changes(args)) as backend:
        yield backend


def endpoint_changes(args: argparse.Namespace) -> dict[str, Any]:
    """The endpoint settings the command's arguments change (None: the config's)."""
    return {"base_url": getattr(args, "base_url", None), "model": getattr(args, "model", None),
            "api_key_env": getattr(args, "api_key_env", None), "timeout_s": getattr(args, "timeout_s", None)}


@contextlib.contextmanager
def planner_endpoint(args: argparse.Namespace, config: Any) -> Iterator[tuple[Any, Any, bool]]:
    """(config with the endpoint applied, the planner's client, loopback?) for the command's arguments
    (the older triple form of :func:`planner_backend`)."""
    with planner_backend(args, config) as backend:
        yield backend.config, backend.client, backend.loopback


def endpoint_error_message(command: str, config: Any, cause: BaseException) -> str:
    """The error text for a VLM that cannot be reached (or fails), with how to get going."""
    from vtdp_ros.planner.vlm_client import VLMConnectionError

    what = "cannot reach the VLM at" if isinstance(cause, VLMConnectionError) else "the VLM failed at"
    return (f"vtdp {command}: error: {what} {config.vlm.base_url}/chat/completions: {cause}\n"
            "  Start an OpenAI-compatible vision server there, point --base-url (or vlm.base_url in "
            "config/vask.yaml) at one, or plan offline: --planner grounded (the default), --planner smollm2, "
            "or --loopback (the keyword rule-table fixture, not a VLM).")


def unplannable_message(command: str, task: str, error: BaseException) -> str:
    return f"vtdp {command}: error: cannot plan task {task}: {error}"


def scene_rgb(task: str, seed: int):  # noqa: ANN201 - numpy array
    """The task's initial scene through the simulated D415 (textured TinyRenderer view), RGB uint8."""
    from sim_bridge.tasks.render import world_rgb
    from sim_bridge.world import SimWorld

    with SimWorld(seed=seed) as world:
        world.reset(task=task, seed=seed)
        return world_rgb(world)


def read_rgb(path: Path):  # noqa: ANN201 - numpy array
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"image: cannot read {path} as an image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _plan(args: argparse.Namespace) -> int:
    from vtdp_ros.planner.knowledge_base import load_vask_config
    from vtdp_ros.planner.service import task_instruction
    from vtdp_ros.planner.vask import PlanningFailedError, UnplannableInstructionError, plan_task
    from vtdp_ros.skills.library import load_skill_library

    instruction = task_instruction(args.task, args.instruction)
    rgb = read_rgb(args.image) if args.image is not None else scene_rgb(args.task, args.seed)
    library = load_skill_library()
    # A ConfigError (e.g. --planner endpoint with no endpoint) or an UnplannableInstructionError is a ValueError:
    # the CLI prints it on one line and exits 2.
    with planner_backend(args, load_vask_config(), library) as backend:
        config = backend.config
        try:
            result = plan_task(instruction, rgb, backend.client, library, config, task=args.task)
        except UnplannableInstructionError as error:
            print(unplannable_message("vask plan", args.task, error), file=sys.stderr)
            return 2
        except PlanningFailedError as error:
            if error.infrastructure_failure:
                print(endpoint_error_message("vask plan", config, error.__cause__), file=sys.stderr)
            else:
                print(f"vtdp vask plan: error: no valid plan for task {args.task} from {backend.describe()}: "
                      f"{error}", file=sys.stderr)
            return 2
    report = _report(args.task, result, backend)
    print(json.dumps(report) if args.json else _text(report, backend.describe()))
    return 0


def _report(task: str, result: Any, backend: Any) -> dict[str, Any]:
    plan = result.plan
    return {"task": task, "instruction": plan.instruction, "plan_id": plan.plan_id, "attempts": result.attempts,
            "steps": [{"skill": s.skill, "params": s.params, "description": s.description} for s in plan.steps],
            "reasoning": result.reasoning, "planner": backend.name, "vlm": backend.info(),
            "rejected_plans": result.rejected_plans, "infrastructure": result.infrastructure}


def _text(report: dict[str, Any], source: str) -> str:
    lines = [f"task {report['task']}: {report['instruction']}", f"planner: {source}",
             f"plan {report['plan_id']} ({report['attempts']} attempt(s)):"]
    for index, step in enumerate(report["steps"], 1):
        lines.append(f"  {index}. {step['skill']:<16} {json.dumps(step['params'])}  {step['description']}")
    if report["reasoning"]:
        lines.append(f"reasoning: {report['reasoning']}")
    if report["infrastructure"]:
        lines.append("endpoint events: " + ", ".join(f"{k} x{v}" for k, v in report["infrastructure"].items()))
    return "\n".join(lines)


def _run(args: argparse.Namespace) -> int:
    """Per episode: reset the scene (task, seed + i), render it, plan with VASK, execute, judge; print figures."""
    from tqdm import tqdm

    from sim_bridge.tasks.render import world_rgb
    from sim_bridge.world import SimWorld
    from vtdp_ros.planner.knowledge_base import load_vask_config
    from vtdp_ros.planner.service import task_instruction
    from vtdp_ros.planner.vask import PlanningFailedError, UnplannableInstructionError, plan_task
    from vtdp_ros.planner.vlm_client import VLMConnectionError
    from vtdp_ros.skills.executor import PlanExecutor, load_executor_config, summarize
    from vtdp_ros.skills.executor.transitions import transition_hooks
    from vtdp_ros.skills.library import load_skill_library

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if getattr(args, "mode", "skills") == "waypoints":
        return _run_waypoints(args)
    instruction = task_instruction(args.task, args.instruction)
    library = load_skill_library()
    executor_config = load_executor_config(args.executor_config)
    if getattr(args, "no_force_penalty", False):
        # the skills' no-F_p ablation checkpoints (models/skills/<skill>/no_force_penalty), same plans and seeds
        executor_config = dataclasses.replace(executor_config, force_penalty=False)
    episodes: list[dict[str, Any]] = []
    infrastructure: dict[str, int] = {}
    with planner_backend(args, load_vask_config(), library) as backend:
        config, client = backend.config, backend.client
        with SimWorld(seed=args.seed) as world:
            for episode in tqdm(range(args.episodes), desc=f"vask run {args.task}", unit="ep", file=sys.stderr):
                seed = args.seed + episode
                world.reset(task=args.task, seed=seed)
                rgb = world_rgb(world)
                try:
                    result = plan_task(instruction, rgb, client, library, config, task=args.task)
                except UnplannableInstructionError as error:  # deterministic: every episode would fail so
                    print(unplannable_message("vask run", args.task, error), file=sys.stderr)
                    return 2
                except PlanningFailedError as error:
                    for key, count in error.infrastructure.items():
                        infrastructure[key] = infrastructure.get(key, 0) + count
                    if isinstance(error.__cause__, VLMConnectionError):
                        print(endpoint_error_message("vask run", config, error.__cause__), file=sys.stderr)
                        return 2
                    # An endpoint error status after retries is infrastructure, counted apart from bad plans.
                    failure = "vlm_error" if error.infrastructure_failure else "plan_failed"
                    episodes.append({"seed": seed, "planned": False, "result": None, "failure": failure,
                                     "plan_error": str(error)})
                    continue
                for key, count in result.infrastructure.items():
                    infrastructure[key] = infrastructure.get(key, 0) + count
                executor = PlanExecutor(world, world.task, executor_config, args.models_dir)
                problem = executor.binding_problem(result.plan)   # schema-valid, but does it bind to this scene?
                if problem is not None:
                    episodes.append({"seed": seed, "planned": False, "result": None, "failure": "plan_unbindable",
                                     "plan_error": problem,
                                     "plan": [{"skill": s.skill, "params": s.params} for s in result.plan.steps]})
                    continue
                # transitions: replanning after a failed step through the same backend, the judge (config/executor.yaml)
                replanner, judge = transition_hooks(backend, instruction, library, args.task,
                                                    executor_config.transitions, world_rgb)
                outcome = executor.execute(result.plan, replanner=replanner, judge=judge)
                episodes.append({"seed": seed, "planned": True, "result": outcome, "failure": outcome.failure,
                                 "plan": [{"skill": s.skill, "params": s.params} for s in result.plan.steps]})
    figures = summarize(args.task, episodes)
    figures["planner"] = {**backend.info(), "infrastructure": infrastructure}
    figures["seeds"] = [args.seed, args.seed + args.episodes - 1]
    if args.episodes_out is not None:
        args.episodes_out.parent.mkdir(parents=True, exist_ok=True)
        args.episodes_out.write_text(json.dumps(
            [{"seed": e["seed"], "planned": e["planned"], "failure": e["failure"], "plan": e.get("plan"),
              "plan_error": e.get("plan_error"), **({"execution": e["result"].to_dict()} if e["result"] else {})}
             for e in episodes], indent=1))
    print(json.dumps(figures) if args.json else _run_text(figures))
    return 0


def _run_waypoints(args: argparse.Namespace) -> int:
    """`vask run --mode waypoints`: per episode reset, estimate the objects from the D415 cloud, get waypoints
    (an endpoint VLM writes them; an offline backend's skill plan is placed at the estimated positions), run them
    with the Cartesian controller; the same figures as the skills mode."""
    from tqdm import tqdm

    from sim_bridge.tasks.render import world_rgb
    from sim_bridge.world import SimWorld
    from vtdp_ros.planner.knowledge_base import load_vask_config
    from vtdp_ros.planner.service import task_instruction
    from vtdp_ros.planner.vask import PlanningFailedError, UnplannableInstructionError, plan_task
    from vtdp_ros.planner.vlm_client import VLMConnectionError, VLMError
    from vtdp_ros.planner.waypoints import (
        CartesianController,
        PerceptionError,
        WaypointPlanError,
        estimate_objects,
        load_waypoint_config,
        place_waypoints,
        vlm_waypoints,
    )
    from vtdp_ros.skills.executor import load_executor_config, summarize
    from vtdp_ros.skills.library import load_skill_library

    instruction = task_instruction(args.task, args.instruction)
    library = load_skill_library()
    settle = load_executor_config(args.executor_config).settle_steps
    waypoint_config = load_waypoint_config()
    episodes: list[dict[str, Any]] = []
    skill_plans: dict[str, Any] = {}  # an offline backend reads no image: one skill plan per instruction
    with planner_backend(args, load_vask_config(), library) as backend:
        config = backend.config
        with SimWorld(seed=args.seed) as world:
            for episode in tqdm(range(args.episodes), desc=f"vask run {args.task} waypoints", unit="ep",
                                file=sys.stderr):
                seed = args.seed + episode
                world.reset(task=args.task, seed=seed)
                rgb = world_rgb(world)
                start_tcp = world.robot.tcp_matrix()[:3, 3]
                try:
                    estimates = estimate_objects(world.capture_camera(), args.task, waypoint_config)
                    if backend.is_vlm:
                        plan, _ = vlm_waypoints(backend.client, config, instruction, rgb, args.task, estimates,
                                                start_tcp, waypoint_config, source=backend.model)
                    else:
                        if instruction not in skill_plans:
                            skill_plans[instruction] = plan_task(instruction, rgb, backend.client, library, config,
                                                                 task=args.task).plan
                        plan = place_waypoints(skill_plans[instruction], estimates, waypoint_config, config.limits,
                                               start_tcp, source=f"placed from the {backend.name} skill plan")
                except UnplannableInstructionError as error:
                    print(unplannable_message("vask run", args.task, error), file=sys.stderr)
                    return 2
                except VLMConnectionError as error:
                    print(endpoint_error_message("vask run", config, error), file=sys.stderr)
                    return 2
                except (PerceptionError, WaypointPlanError, PlanningFailedError, VLMError) as error:
                    failure = ("perception_failed" if isinstance(error, PerceptionError)
                               else "vlm_error" if isinstance(error, VLMError) else "plan_failed")
                    episodes.append({"seed": seed, "planned": False, "result": None, "failure": failure,
                                     "plan_error": str(error)})
                    continue
                outcome = CartesianController(world, world.task, waypoint_config, settle).execute(plan)
                episodes.append({"seed": seed, "planned": True, "result": outcome, "failure": outcome.failure,
                                 "plan": plan.to_dict()["waypoints"],
                                 "estimates": {k: v.to_dict() for k, v in estimates.items()}})
    figures = summarize(args.task, episodes)
    figures["mode"] = "waypoints"
    figures["planner"] = {**backend.info(), "waypoints_by": "VLM" if backend.is_vlm else
                          f"placed from the {backend.name} skill plan at cloud-estimated positions"}
    figures["seeds"] = [args.seed, args.seed + args.episodes - 1]
    if args.episodes_out is not None:
        args.episodes_out.parent.mkdir(parents=True, exist_ok=True)
        args.episodes_out.write_text(json.dumps(
            [{"seed": e["seed"], "planned": e["planned"], "failure": e["failure"], "waypoints": e.get("plan"),
              "estimates": e.get("estimates"), "plan_error": e.get("plan_error"),
              **({"execution": e["result"].to_dict()} if e["result"] else {})} for e in episodes], indent=1))
    print(json.dumps(figures) if args.json else _run_text(figures))
    return 0


def _run_text(figures: dict[str, Any]) -> str:
    first, last = figures["seeds"]
    lines = [f"task {figures['task']}: {figures['episodes']} episode(s), seeds {first}..{last}"
             + (" (loopback keyword planner: a rule table, not a VLM)" if figures["planner"]["loopback"] else
                f" (planner: {figures['planner']['planner']})"),
             f"  plan success rate   {figures['plan_success_rate']:.2f}",
             f"  task success rate   {figures['task_success_rate']:.2f}",
             f"  success path length {figures['mean_success_path_length_steps']} steps",
             f"  contact force       {figures['mean_contact_force_n']} N (contact periods, both pads)",
             "  skill step success  " + ", ".join(f"{k} {v:.2f}" for k, v in figures["skill_step_success"].items()),
             "  failures            " + (", ".join(f"{k} x{v}" for k, v in figures["failures"].items()) or "none"),
             f"  scripted helpers    {', '.join(figures['scripted_helpers']['names'])}: "
             f"{figures['scripted_helpers']['share_of_control_steps']:.0%} of the control steps"]
    return "\n".join(lines)
