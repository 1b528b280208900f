"""`vtdp datagen`: VASK demonstration generation, one rosbag2 (MCAP) per episode, filtered as in the paper.

Per episode: reset the task scene (seed + i), plan with VASK from the instruction and the scene's RGB (``--planner``:
grounded by default, offline; smollm2; keyword / ``--loopback``: the keyword rule-table fixture, not a VLM;
endpoint: an OpenAI-compatible VLM), execute
with the trained skills while recording every control step (vtdp_ros.datagen.recording), then keep the
episode only if the task succeeded with low contact force (config/datagen.yaml); rejected bags go to
``<out>/rejected/``; ``<out>/manifest.json`` lists every episode. No ROS graph is involved.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from vtdp_ros import arguments
from vtdp_ros.commands.vask import add_endpoint_arguments, endpoint_error_message, planner_backend
from vtdp_ros.datagen.filtering import EXECUTION_ERROR, MANIFEST

TASKS = ["OS", "OP", "CP", "PB"]


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("datagen", help="record VASK demonstrations as rosbag2 and filter them")
    parser.add_argument("--task", required=True, choices=TASKS)
    parser.add_argument("--episodes", type=arguments.positive_int, default=1)
    parser.add_argument("--seed", type=arguments.seed, default=0,
                        help="scene seed of the first episode (episode i: seed + i)")
    parser.add_argument("--out", type=arguments.output_dir, default=None,
                        help="output folder (default: <out_root>/<task>)")
    parser.add_argument("--instruction", default="", help="default: the task's config instruction")
    add_endpoint_arguments(parser)
    parser.add_argument("--models-dir", type=arguments.existing_dir, default=None,
                        help="skill checkpoints (default: models/skills)")
    parser.add_argument("--config", type=arguments.existing_file, default=None,
                        help="datagen config (default: config/datagen.yaml)")
    parser.add_argument("--workers", type=arguments.positive_int, default=1,
                        help="worker processes recording episodes (default 1: in this process); planning stays "
                             "in this process, and each episode depends only on its seed. With --via graph: K "
                             "graphs at once, each in a ROS domain of its own")
    parser.add_argument("--resume", action="store_true",
                        help="continue an interrupted run into --out: episodes the manifest lists as finished "
                             "are not recorded again (interrupted ones are)")
    parser.add_argument("--policy-rgb-px", type=arguments.nonnegative_int, default=None,
                        help="record the D415 colour frame at N x N on /vtdp/policy/rgb every step, for the RGB "
                             "policy variants (default: config recording.policy_rgb_size_px; 0 = off)")
    parser.add_argument("--via", choices=["inprocess", "graph"], default="inprocess",
                        help="inprocess (default, fast): the skills run in this process; graph: through the lockstep "
                             "sim graph (config/graphs/sim_datagen.yaml: vlm_planner_node plans, skill_executor_node "
                             "executes, recorder_node records)")
    parser.add_argument("--replan", action=argparse.BooleanOptionalAction, default=True,
                        help="after a failed skill, ask the planner again (transitions.max_replans in "
                             "config/executor.yaml), as vtdp vask run does; each worker replans through its own "
                             "backend (default: on; --no-replan: a failed step ends the episode)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=_datagen)


def _datagen(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from sim_bridge.tasks.render import world_rgb
    from vtdp_ros.commands.vask import endpoint_changes, planner_name
    from vtdp_ros.datagen.generate import PlanExecutorFactory, PlanFailed, ReplanSpec, generate, sharing_replan_backend
    from vtdp_ros.datagen.interrupts import Interrupted
    from vtdp_ros.datagen.recording import load_datagen_config
    from vtdp_ros.datagen.workers import WorkerDied
    from vtdp_ros.planner.knowledge_base import load_vask_config
    from vtdp_ros.planner.service import task_instruction
    from vtdp_ros.planner.vask import PlanningFailedError, plan_task
    from vtdp_ros.planner.vlm_client import VLMConnectionError
    from vtdp_ros.skills.library import load_skill_library

    config = load_datagen_config(args.config)
    if args.policy_rgb_px is not None:
        config = dataclasses.replace(config, policy_rgb_size_px=args.policy_rgb_px)
    out = args.out if args.out is not None else Path(config.out_root) / args.task
    if args.out is None:
        arguments.check_output_dir(out, "out_root of the datagen config")
    if args.seed + args.episodes - 1 > arguments.MAX_SEED:
        raise arguments.usage_error(f"--seed {args.seed} + --episodes {args.episodes} runs past the largest seed "
                         f"{arguments.MAX_SEED}")
    instruction = task_instruction(args.task, args.instruction)
    if getattr(args, "via", "inprocess") == "graph":
        return _datagen_via_graph(args, config, out, instruction)
    library = load_skill_library()
    vask_config = load_vask_config()
    replan = None
    if getattr(args, "replan", True):
        endpoint = tuple(sorted(endpoint_changes(args).items()))   # picklable and hashable
        replan = ReplanSpec(planner_name(args, vask_config), instruction, args.task, endpoint)
    with planner_backend(args, vask_config, library) as backend, sharing_replan_backend(replan, backend):
        vask, client = backend.config, backend.client

        def planner(world: Any, seed: int) -> Any:
            try:
                return plan_task(instruction, world_rgb(world), client, library, vask, task=args.task).plan
            except PlanningFailedError as error:
                if isinstance(error.__cause__, VLMConnectionError):
                    raise
                raise PlanFailed(str(error)) from error

        def progress(items: Any) -> Any:
            return tqdm(items, desc=f"datagen {args.task}", unit="ep", file=sys.stderr)

        try:
            figures = generate(args.task, args.episodes, args.seed, out, planner, config,
                               PlanExecutorFactory(None, args.models_dir, replan), progress, workers=args.workers,
                               resume=args.resume)
        except FileExistsError as error:  # an existing bag, or another live run holds the folder's lock
            print(f"vtdp datagen: error: {error}", file=sys.stderr)
            return 2
        except WorkerDied as error:
            print(f"vtdp datagen: error: {error}", file=sys.stderr)
            return 1
        except Interrupted as stop:  # the open episode's bag is in rejected/, listed as interrupted
            print(f"vtdp datagen: {stop}; an episode being recorded was closed into {out / 'rejected'} (reason "
                  f"'interrupted'); finished episodes are kept", file=sys.stderr)
            return stop.exit_code
        except PlanningFailedError as error:
            print(endpoint_error_message("datagen", vask, error.__cause__), file=sys.stderr)
            return 2
    figures["planner"] = backend.info()
    print(json.dumps(figures) if args.json else _text(figures))
    return _infrastructure_exit(figures, out)


def _datagen_via_graph(args: argparse.Namespace, config: Any, out: Path, instruction: str) -> int:
    """``--via graph``: the episodes through the lockstep sim graph (vtdp_ros.datagen.graph); ``--workers K``
    runs K graphs at once, each in a ROS domain of its own."""
    from tqdm import tqdm

    from vtdp_ros.commands.vask import planner_name
    from vtdp_ros.datagen.graph import generate_via_graph
    from vtdp_ros.planner.knowledge_base import load_vask_config

    if getattr(args, "resume", False):
        raise arguments.usage_error("--via graph does not resume a run (record into a new --out)")
    name = planner_name(args, load_vask_config())
    planner = {"planner": name, "base_url": args.base_url or "", "model": args.model or "",
               "api_key_env": args.api_key_env, "timeout_s": args.timeout_s}
    try:
        figures = generate_via_graph(args.task, args.episodes, args.seed, out, config, instruction, planner,
                                     args.models_dir, replan=getattr(args, "replan", True),
                                     workers=getattr(args, "workers", 1),
                                     progress=lambda items: tqdm(
                                         items, desc=f"datagen {args.task} (graph)", unit="ep", file=sys.stderr))
    except FileExistsError as error:
        print(f"vtdp datagen: error: {error}", file=sys.stderr)
        return 2
    figures["planner"] = {"planner": name, "in": "vlm_planner_node"}
    print(json.dumps(figures) if args.json else _text(figures))
    return _infrastructure_exit(figures, out)


def _infrastructure_exit(figures: dict[str, Any], out: Path) -> int:
    """1 when every episode failed to execute at all (a missing checkpoint, a broken models dir): such a run
    recorded no demonstrations, which must not look like success to a script; the last error is printed."""
    if figures["rejected"].get(EXECUTION_ERROR, 0) < figures["episodes"]:
        return 0
    failures = [e.get("failure") for e in json.loads((out / MANIFEST).read_text()).get("episodes", [])
                if e.get("reject_reason") == EXECUTION_ERROR and e.get("failure")]
    print(f"vtdp datagen: error: all {figures['episodes']} episode(s) failed to execute"
          + (f"; last error: {failures[-1]}" if failures else ""), file=sys.stderr)
    return 1


def _text(figures: dict[str, Any]) -> str:
    rejected = ", ".join(f"{k} x{v}" for k, v in figures["rejected"].items()) or "none"
    return "\n".join([
        f"task {figures['task']}: {figures['episodes']} episode(s), {figures['recorded']} recorded, "
        f"{figures['kept']} kept ({figures['kept_rate']:.0%})",
        f"  rejected            {rejected}",
        f"  contact force kept  {figures['mean_contact_force_n_kept']} N (mean, contact periods, both pads)",
        f"  out                 {figures['out']} (manifest.json; rejected bags under rejected/)",
        f"  time                {figures['seconds_per_episode']} s per episode, {figures['kept_per_hour']} kept "
        f"per hour ({figures['workers']} worker(s); {figures['resumed_finished']} finished earlier)"])
