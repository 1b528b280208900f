"""`vtdp planners compare`: the paper's Table 2 (trajectory-generation success per planner backend and task).

An episode's trajectory generation succeeds when the backend gives a valid plan AND executing it with the
trained skills (as `vtdp vask run` does: the same executor, transition judge and bounded replanning through the
same backend) achieves the task. Per backend, a plan is computed once per (instruction, scene): the offline
backends (grounded, smollm2, keyword) read no image, so their scene is the task's knowledge-base scene and
they plan once per task; an endpoint VLM reads the rendered image, so it plans once per seed. An execution is
shared between backends only when it cannot depend on the backend: same task, seed and plan, no replanning
asked for, and the predicate as the transition judge (the count is in the JSON as ``shared_executions``).

``--save`` writes the markdown table (beside the paper's Table 2) to docs/planners_table2.md (or the given
path); without it the table is printed only.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path
from typing import Any

from vtdp_ros import arguments

TASKS = ("OS", "OP", "CP", "PB")
DEFAULT_TABLE = Path("docs/planners_table2.md")
# The paper's Table 2 (trajectory-generation success, pretrained VLMs + the atomic skills), for the side by side
PAPER_TABLE2: dict[str, dict[str, float]] = {
    "Doubao-pro": {"OS": 0.96, "OP": 0.81, "CP": 0.5, "PB": 0.58, "Avg": 0.713},
    "Doubao-lite": {"OS": 0.19, "OP": 0.20, "CP": 0.22, "PB": 0.13, "Avg": 0.185},
    "Qwen-max": {"OS": 0.96, "OP": 0.55, "CP": 0.67, "PB": 0.50, "Avg": 0.670},
    "Qwen2.5-7b": {"OS": 0.13, "OP": 0.00, "CP": 0.00, "PB": 0.00, "Avg": 0.033},
    "Qwen2.5-32b": {"OS": 0.86, "OP": 0.65, "CP": 0.56, "PB": 0.28, "Avg": 0.588},
    "Qwen2.5-72b": {"OS": 0.91, "OP": 0.54, "CP": 0.51, "PB": 0.47, "Avg": 0.608},
}


def _task_list(text: str) -> list[str]:
    names = [t.strip().upper() for t in text.split(",") if t.strip()]
    bad = [t for t in names if t not in TASKS]
    if not names or bad or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"expected a comma list of distinct tasks from {','.join(TASKS)}, "
                                         f"got {text!r}")
    return names


def _backend_list(text: str) -> list[str]:
    from vtdp_ros.planner.knowledge_base import PLANNERS

    names = [b.strip().lower() for b in text.split(",") if b.strip()]
    bad = [b for b in names if b not in PLANNERS]
    if not names or bad or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"expected a comma list of distinct backends from {','.join(PLANNERS)}, "
                                         f"got {text!r}")
    return names


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("planners", help="compare planner backends (the paper's Table 2)")
    sub = parser.add_subparsers(dest="planners_command", required=True)
    compare = sub.add_parser("compare", help="trajectory-generation success (valid plan AND task success) per "
                                             "backend and task, beside the paper's Table 2")
    compare.add_argument("--tasks", type=_task_list, default=list(TASKS), help="comma list (default OS,OP,CP,PB)")
    compare.add_argument("--episodes", type=arguments.positive_int, default=20, help="episodes per task (seeds)")
    compare.add_argument("--seed", type=arguments.seed, default=0, help="scene seed of the first episode")
    compare.add_argument("--backends", type=_backend_list, default=["grounded", "smollm2", "keyword"],
                         help="comma list of grounded, smollm2, keyword, endpoint (default grounded,smollm2,keyword)")
    compare.add_argument("--base-url", default=None, help="the endpoint backend's VLM (default: vlm.base_url)")
    compare.add_argument("--model", default=None, help="the endpoint backend's model (default: vlm.model)")
    compare.add_argument("--api-key-env", default=None, help="environment variable with the endpoint's API key")
    compare.add_argument("--timeout-s", type=arguments.positive_float, default=None,
                         help="per-request timeout of the endpoint in seconds")
    compare.add_argument("--models-dir", type=arguments.existing_dir, default=None,
                         help="skill checkpoints (default: models/skills)")
    compare.add_argument("--save", nargs="?", const=str(DEFAULT_TABLE), default=None, type=arguments.output_file,
                         help=f"write the markdown table there (default path {DEFAULT_TABLE})")
    compare.add_argument("--json", action="store_true", help="print one JSON object (else the markdown table)")
    compare.set_defaults(func=_compare)


def _compare(args: argparse.Namespace) -> int:
    save = arguments.check_output_file(Path(args.save), "--save") if args.save is not None else None  # const path
    figures = compare(args.tasks, args.episodes, args.seed, args.backends, models_dir=args.models_dir,
                      endpoint={"base_url": args.base_url, "model": args.model, "api_key_env": args.api_key_env,
                                "timeout_s": args.timeout_s})
    table = markdown_table(figures)
    if save is not None:
        save.parent.mkdir(parents=True, exist_ok=True)
        save.write_text(table)
        figures["saved"] = str(save)
    print(json.dumps(figures) if args.json else table)
    return 0


def compare(tasks: list[str], episodes: int, seed: int, backends: list[str], models_dir: Path | None = None,
            endpoint: dict[str, Any] | None = None, executor_config: Any = None) -> dict[str, Any]:
    """Per backend and task: trajectory-generation success over ``episodes`` seeds (seed..seed+episodes-1)."""
    from tqdm import tqdm

    from sim_bridge.tasks.render import world_rgb
    from sim_bridge.world import SimWorld
    from vtdp_ros.planner.backends import open_planner
    from vtdp_ros.planner.knowledge_base import load_vask_config
    from vtdp_ros.planner.service import task_instruction
    from vtdp_ros.skills.executor import load_executor_config
    from vtdp_ros.skills.library import load_skill_library

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    library = load_skill_library()
    executor_config = executor_config or load_executor_config()
    vask = load_vask_config()
    shared: dict[tuple[str, int, str], Any] = {}  # (task, seed, plan JSON) -> EpisodeResult, backend-independent
    counts = {"executions": 0, "shared_executions": 0}
    results: dict[str, Any] = {}
    started_all = time.perf_counter()
    with SimWorld(seed=seed) as world:
        for name in backends:
            changes = dict(endpoint or {}) if name == "endpoint" else {}
            with open_planner(name, vask, library, **changes) as backend:
                per_task: dict[str, Any] = {}
                for task in tasks:
                    instruction = task_instruction(task)
                    bar = tqdm(range(episodes), desc=f"compare {name} {task}", unit="ep", file=sys.stderr)
                    per_task[task] = _task_figures(world, backend, task, instruction, seed, bar, library,
                                                   executor_config, models_dir, shared, counts, world_rgb)
                rates = [per_task[t]["success_rate"] for t in tasks]
                results[name] = {"info": backend.info(), "describe": backend.describe(), "tasks": per_task,
                                 "avg": round(sum(rates) / len(rates), 4)}
    return {"metric": "trajectory-generation success = valid plan AND task success",
            "tasks": list(tasks), "episodes": episodes, "seeds": [seed, seed + episodes - 1],
            "backends": results, **counts, "seconds": round(time.perf_counter() - started_all, 1),
            "paper_table2": PAPER_TABLE2}


def _task_figures(world: Any, backend: Any, task: str, instruction: str, seed: int, seeds: Any, library: Any,
                  executor_config: Any, models_dir: Path | None, shared: dict, counts: dict[str, int],
                  render: Any) -> dict[str, Any]:
    from vtdp_ros.planner.vask import PlanningFailedError, UnplannableInstructionError, plan_task
    from vtdp_ros.skills.executor import PlanExecutor
    from vtdp_ros.skills.executor.transitions import transition_hooks

    plans: dict[tuple[str, str | None], Any] = {}  # (instruction, scene) -> PlanResult or the error text
    planning_s = 0.0
    outcomes: list[dict[str, Any]] = []
    vlm_judged = bool(executor_config.transitions.vlm_judge and backend.is_vlm)
    for index in seeds:
        episode_seed = seed + index
        world.reset(task=task, seed=episode_seed)
        rgb = render(world)
        # an offline backend reads no image: its scene is the task's (knowledge-base) scene, one plan per task
        scene = hashlib.sha1(rgb.tobytes()).hexdigest() if backend.is_vlm else f"kb:{task}"
        key = (instruction, scene)
        if key not in plans:
            began = time.perf_counter()
            try:
                plans[key] = plan_task(instruction, rgb, backend.client, library, backend.config, task=task)
            except (PlanningFailedError, UnplannableInstructionError) as error:
                kind = ("vlm_error" if isinstance(error, PlanningFailedError) and error.infrastructure_failure
                        else "plan_failed")
                plans[key] = (kind, f"{type(error).__name__}: {error}")
            planning_s += time.perf_counter() - began
        planned = plans[key]
        if isinstance(planned, tuple):
            outcomes.append({"seed": episode_seed, "valid_plan": False, "task_success": False,
                             "failure": planned[0], "error": planned[1]})
            continue
        plan_json = json.dumps([{"skill": s.skill, "params": s.params} for s in planned.plan.steps], sort_keys=True)
        cache_key = (task, episode_seed, plan_json)
        result = shared.get(cache_key) if not vlm_judged else None
        if result is not None:
            counts["shared_executions"] += 1
        else:
            executor = PlanExecutor(world, world.task, executor_config, models_dir)
            problem = executor.binding_problem(planned.plan)   # not a valid plan for the table; the run goes on
            if problem is not None:
                outcomes.append({"seed": episode_seed, "valid_plan": False, "task_success": False,
                                 "failure": "plan_unbindable", "error": problem})
                continue
            replanner, judge = transition_hooks(backend, instruction, library, task, executor_config.transitions,
                                                render)
            result = executor.execute(planned.plan, replanner=replanner, judge=judge)
            counts["executions"] += 1
            # the backend played no part after the plan: the same plan on the same seed gives this result
            if not vlm_judged and result.replans == 0 and not result.replan_errors:
                shared[cache_key] = result
        outcomes.append({"seed": episode_seed, "valid_plan": True, "task_success": bool(result.task_success),
                         "failure": result.failure, "control_steps": result.control_steps,
                         "replans": result.replans})
    n = len(outcomes)
    valid = sum(o["valid_plan"] for o in outcomes)
    success = sum(o["valid_plan"] and o["task_success"] for o in outcomes)
    failures: dict[str, int] = {}
    for outcome in outcomes:
        if outcome["failure"]:
            failures[outcome["failure"]] = failures.get(outcome["failure"], 0) + 1
    distinct = {json.dumps([s.skill for s in p.plan.steps]) for p in plans.values() if not isinstance(p, tuple)}
    return {"success_rate": round(success / n, 4), "valid_plan_rate": round(valid / n, 4),
            "task_success_given_plan": round(success / valid, 4) if valid else None,
            "plans_computed": len(plans), "plan_skills": sorted(json.loads(d) for d in distinct),
            "planning_s": round(planning_s, 2), "failures": dict(sorted(failures.items())),
            "plan_errors": sorted({p[1] for p in plans.values() if isinstance(p, tuple)}),
            "episodes": outcomes}


def markdown_table(figures: dict[str, Any]) -> str:
    """This repository's backends (measured) above the paper's Table 2 rows (quoted), same columns."""
    tasks = figures["tasks"]
    first, last = figures["seeds"]
    header = "| planner | " + " | ".join(tasks) + " | Avg |"
    rule = "|---|" + "---|" * (len(tasks) + 1)
    lines = ["# Table 2: trajectory-generation success (valid plan AND task success)", "",
             f"Measured here: `vtdp planners compare --tasks {','.join(tasks)} --episodes {figures['episodes']} "
             f"--seed {first} --backends {','.join(figures['backends'])}` (seeds {first}-{last} per task; "
             f"{figures['executions']} executions, {figures['shared_executions']} shared between backends with the "
             f"same plan and no replanning; {figures['seconds']} s). Paper rows: its Table 2 (pretrained VLMs + "
             "its atomic skills, quoted).", "", header, rule]
    for name, data in figures["backends"].items():
        cells = [f"{data['tasks'][t]['success_rate']:.2f}" for t in tasks]
        lines.append(f"| **{name}** ({data['info']['model']}; this repo) | " + " | ".join(cells)
                     + f" | {data['avg']:.3f} |")
    for name, row in PAPER_TABLE2.items():
        cells = [f"{row[t]:.2f}" for t in tasks]
        avg = row["Avg"] if len(tasks) == len(TASKS) else sum(row[t] for t in tasks) / len(tasks)
        lines.append(f"| {name} (paper) | " + " | ".join(cells) + f" | {avg:.3f} |")
    lines += ["", "Per backend and task (this repo): valid-plan rate / task success given a plan / plans computed "
              "/ planning seconds / failures:", ""]
    for name, data in figures["backends"].items():
        for task in tasks:
            t = data["tasks"][task]
            plans = "; ".join(" -> ".join(p) for p in t["plan_skills"]) or "none"
            failures = ", ".join(f"{k} x{v}" for k, v in t["failures"].items()) or "none"
            lines.append(f"- {name} {task}: valid {t['valid_plan_rate']:.2f}, success given plan "
                         f"{t['task_success_given_plan']}, {t['plans_computed']} plan(s) [{plans}], "
                         f"{t['planning_s']} s planning, failures: {failures}")
    return "\n".join(lines) + "\n"
