"""`vtdp vask plan`: plan a benchmark task with the VASK planner from its instruction and an RGB scene image.

Without ``--image`` the task's scene (task, seed) is reset in a fresh simulator and seen through the
simulated D415 with the textured TinyRenderer view (sim_bridge.tasks.render.render_view, the code path of
`vtdp tasks render --view d415`). ``--loopback`` answers with the local keyword planner
(vtdp_ros.planner.loopback_vlm): a rule table standing in for the VLM, not a VLM. No ROS is involved.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from vtdp_ros import arguments

TASKS = ["OS", "OP", "CP", "PB"]
RENDER_SCALE = 2  # the D415 profile (424x240) doubled: the VLM gets more pixels than the depth stream has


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
    run.add_argument("--episodes-out", type=arguments.output_file, default=None,
                     help="write every episode's step records (JSON)")
    run.add_argument("--json", action="store_true", help="print one JSON object")
    run.set_defaults(func=_run)


def add_endpoint_arguments(parser: argparse.ArgumentParser) -> None:
    """--loopback / --base-url / --model, shared by every command that talks to the VLM."""
    parser.add_argument("--loopback", action="store_true",
                        help="plan with the local keyword planner (a rule table, not a VLM) instead of the endpoint")
    parser.add_argument("--base-url", default=None, help="VLM endpoint (default: config/vask.yaml vlm.base_url)")
    parser.add_argument("--model", default=None, help="model name (default: config/vask.yaml vlm.model)")


@contextlib.contextmanager
def planner_endpoint(args: argparse.Namespace, config: Any) -> Iterator[tuple[Any, Any, bool]]:
    """(config with the endpoint applied, its ChatCompletionsClient, loopback?) for the command's arguments.

    With --loopback the local keyword planner (a rule table, not a VLM) is served for the duration.
    """
    from vtdp_ros.planner.loopback_vlm import LoopbackVLMServer, keyword_planner
    from vtdp_ros.planner.service import with_endpoint
    from vtdp_ros.planner.vlm_client import ChatCompletionsClient

    server = LoopbackVLMServer(keyword_planner).start() if args.loopback else None
    try:
        if server is not None:
            changes = {"base_url": server.base_url, "model": server.model}
        else:
            changes = {k: v for k, v in (("base_url", args.base_url), ("model", args.model)) if v}
        config = with_endpoint(config, **changes)
        yield config, ChatCompletionsClient.from_endpoint(config.vlm), server is not None
    finally:
        if server is not None:
            server.close()


def endpoint_error_message(command: str, config: Any, cause: BaseException) -> str:
    """The error text for a VLM that cannot be reached (or fails), with how to get going."""
    from vtdp_ros.planner.vlm_client import VLMConnectionError

    what = "cannot reach the VLM at" if isinstance(cause, VLMConnectionError) else "the VLM failed at"
    return (f"vtdp {command}: error: {what} {config.vlm.base_url}/chat/completions: {cause}\n"
            "  Start an OpenAI-compatible vision server there, point vlm.base_url in config/vask.yaml "
            "(or --base-url) at one, or add --loopback to plan with the local keyword planner "
            "(a rule table, not a VLM).")


def scene_rgb(task: str, seed: int):  # noqa: ANN201 - numpy array
    """The task's initial scene through the simulated D415 (textured TinyRenderer view), RGB uint8."""
    from sim_bridge.world import SimWorld

    with SimWorld(seed=seed) as world:
        world.reset(task=task, seed=seed)
        return world_rgb(world)


def world_rgb(world):  # noqa: ANN001, ANN201 - SimWorld -> numpy array
    """The world's current scene through the simulated D415 (textured TinyRenderer view), RGB uint8."""
    from sim_bridge.tasks.render import render_view

    intrinsics = world.camera.intrinsics
    return render_view(world, "d415", intrinsics.width * RENDER_SCALE, intrinsics.height * RENDER_SCALE)


def read_rgb(path: Path):  # noqa: ANN201 - numpy array
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"image: cannot read {path} as an image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _plan(args: argparse.Namespace) -> int:
    from vtdp_ros.planner.knowledge_base import load_vask_config
    from vtdp_ros.planner.service import task_instruction
    from vtdp_ros.planner.vask import PlanningFailedError, plan_task
    from vtdp_ros.planner.vlm_client import VLMError
    from vtdp_ros.skills.library import load_skill_library

    instruction = task_instruction(args.task, args.instruction)
    rgb = read_rgb(args.image) if args.image is not None else scene_rgb(args.task, args.seed)
    library = load_skill_library()
    with planner_endpoint(args, load_vask_config()) as (config, client, loopback):
        try:
            result = plan_task(instruction, rgb, client, library, config, task=args.task)
        except PlanningFailedError as error:
            if isinstance(error.__cause__, VLMError):
                print(endpoint_error_message("vask plan", config, error.__cause__), file=sys.stderr)
            else:
                print(f"vtdp vask plan: error: no valid plan for task {args.task} from "
                      f"{config.vlm.base_url}/chat/completions: {error}", file=sys.stderr)
            return 2
    report = _report(args.task, result, config.vlm.base_url, config.vlm.model, loopback)
    print(json.dumps(report) if args.json else _text(report))
    return 0


def _report(task: str, result: Any, base_url: str, model: str, loopback: bool) -> dict[str, Any]:
    plan = result.plan
    return {"task": task, "instruction": plan.instruction, "plan_id": plan.plan_id, "attempts": result.attempts,
            "steps": [{"skill": s.skill, "params": s.params, "description": s.description} for s in plan.steps],
            "reasoning": result.reasoning, "vlm": {"base_url": base_url, "model": model, "loopback": loopback}}


def _text(report: dict[str, Any]) -> str:
    vlm = report["vlm"]
    source = (f"{vlm['model']} at {vlm['base_url']}" + (" (loopback keyword planner: a rule table, not a VLM)"
                                                        if vlm["loopback"] else ""))
    lines = [f"task {report['task']}: {report['instruction']}", f"planner: {source}",
             f"plan {report['plan_id']} ({report['attempts']} attempt(s)):"]
    for index, step in enumerate(report["steps"], 1):
        lines.append(f"  {index}. {step['skill']:<16} {json.dumps(step['params'])}  {step['description']}")
    if report["reasoning"]:
        lines.append(f"reasoning: {report['reasoning']}")
    return "\n".join(lines)


def _run(args: argparse.Namespace) -> int:
    """Per episode: reset the scene (task, seed + i), render it, plan with VASK, execute, judge; print figures."""
    from tqdm import tqdm

    from sim_bridge.world import SimWorld
    from vtdp_ros.planner.knowledge_base import load_vask_config
    from vtdp_ros.planner.service import task_instruction
    from vtdp_ros.planner.vask import PlanningFailedError, plan_task
    from vtdp_ros.planner.vlm_client import VLMConnectionError
    from vtdp_ros.skills.executor import PlanExecutor, load_executor_config, summarize
    from vtdp_ros.skills.library import load_skill_library

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    instruction = task_instruction(args.task, args.instruction)
    library = load_skill_library()
    executor_config = load_executor_config(args.executor_config)
    episodes: list[dict[str, Any]] = []
    with planner_endpoint(args, load_vask_config()) as (config, client, loopback):
        with SimWorld(seed=args.seed) as world:
            for episode in tqdm(range(args.episodes), desc=f"vask run {args.task}", unit="ep", file=sys.stderr):
                seed = args.seed + episode
                world.reset(task=args.task, seed=seed)
                rgb = world_rgb(world)
                try:
                    result = plan_task(instruction, rgb, client, library, config, task=args.task)
                except PlanningFailedError as error:
                    if isinstance(error.__cause__, VLMConnectionError):
                        print(endpoint_error_message("vask run", config, error.__cause__), file=sys.stderr)
                        return 2
                    episodes.append({"seed": seed, "planned": False, "result": None, "failure": "plan_failed",
                                     "plan_error": str(error)})
                    continue
                executor = PlanExecutor(world, world.task, executor_config, args.models_dir)
                outcome = executor.execute(result.plan)
                episodes.append({"seed": seed, "planned": True, "result": outcome, "failure": outcome.failure,
                                 "plan": [{"skill": s.skill, "params": s.params} for s in result.plan.steps]})
    figures = summarize(args.task, episodes)
    figures["planner"] = {"base_url": config.vlm.base_url, "model": config.vlm.model, "loopback": loopback}
    figures["seeds"] = [args.seed, args.seed + args.episodes - 1]
    if args.episodes_out is not None:
        args.episodes_out.parent.mkdir(parents=True, exist_ok=True)
        args.episodes_out.write_text(json.dumps(
            [{"seed": e["seed"], "planned": e["planned"], "failure": e["failure"], "plan": e.get("plan"),
              "plan_error": e.get("plan_error"), **({"execution": e["result"].to_dict()} if e["result"] else {})}
             for e in episodes], indent=1))
    print(json.dumps(figures) if args.json else _run_text(figures))
    return 0


def _run_text(figures: dict[str, Any]) -> str:
    first, last = figures["seeds"]
    lines = [f"task {figures['task']}: {figures['episodes']} episode(s), seeds {first}..{last}"
             + (" (loopback keyword planner: a rule table, not a VLM)" if figures["planner"]["loopback"] else ""),
             f"  plan success rate   {figures['plan_success_rate']:.2f}",
             f"  task success rate   {figures['task_success_rate']:.2f}",
             f"  success path length {figures['mean_success_path_length_steps']} steps",
             f"  contact force       {figures['mean_contact_force_n']} N (contact periods, both pads)",
             "  skill step success  " + ", ".join(f"{k} {v:.2f}" for k, v in figures["skill_step_success"].items()),
             "  failures            " + (", ".join(f"{k} x{v}" for k, v in figures["failures"].items()) or "none"),
             f"  scripted helpers    {', '.join(figures['scripted_helpers']['names'])}: "
             f"{figures['scripted_helpers']['share_of_control_steps']:.0%} of the control steps"]
    return "\n".join(lines)
