"""`vtdp tasks {check,render,list}`: the four benchmark tasks (OS, OP, CP, PB).

`check` runs the scripted privileged reference solution (sim_bridge.tasks.reference) to prove each
task is solvable; it is a test oracle, not a skill and not a source of demonstrations.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from vtdp_ros import arguments

TASKS = ["OS", "OP", "CP", "PB"]


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("tasks", help="check (reference oracle) / render / list the benchmark tasks")
    sub = parser.add_subparsers(dest="tasks_command", required=True)
    check = sub.add_parser("check", help="success rate of the privileged reference solution")
    check.add_argument("--task", required=True, choices=TASKS)
    check.add_argument("--episodes", type=arguments.positive_int, default=50)
    check.add_argument("--seed", type=arguments.seed, default=0, help="first episode seed (episode i uses seed + i)")
    check.add_argument("--json", action="store_true", help="print one JSON object")
    check.set_defaults(func=_check)
    render = sub.add_parser("render", help="render a task's initial scene to a PNG")
    render.add_argument("--task", required=True, choices=TASKS)
    render.add_argument("--out", type=arguments.output_file, required=True)
    render.add_argument("--seed", type=arguments.seed, default=0)
    render.add_argument("--view", default="overview", help="overview, front or d415")
    render.add_argument("--width", type=arguments.positive_int, default=960)
    render.add_argument("--height", type=arguments.positive_int, default=640)
    render.add_argument("--no-caption", action="store_true")
    render.add_argument("--solved", action="store_true", help="render the reference solution's end state")
    render.set_defaults(func=_render)
    listing = sub.add_parser("list", help="task names and instructions")
    listing.set_defaults(func=_list)


def _check(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from sim_bridge.contacts import ForceStatistics
    from sim_bridge.tasks.reference import run_reference
    from sim_bridge.world import SimWorld

    if args.episodes <= 0:
        raise ValueError("episodes: must be > 0")
    successes, steps, stops = 0, [], 0
    forces = ForceStatistics()   # pooled over every episode's control steps (whole-hand contact periods)
    start = time.perf_counter()
    with SimWorld(seed=args.seed) as world:
        bar = tqdm(range(args.episodes), desc=f"tasks check {args.task}", unit="ep", file=sys.stderr)
        for i in bar:
            result = run_reference(world, args.task, seed=args.seed + i)
            successes += int(result.success)
            stops += int(result.protective_stop is not None)
            if result.forces is not None:
                forces.extend(result.forces)
            if result.success:
                steps.append(result.steps)
            bar.set_postfix(success=f"{successes}/{i + 1}", stops=stops)
    figures = {"task": args.task, "episodes": args.episodes, "success_rate": successes / args.episodes,
               "mean_success_steps": (sum(steps) / len(steps)) if steps else None,
               "wall_s": round(time.perf_counter() - start, 1),
               "protective_stops": stops,
               "mean_hand_force_n": round(forces.mean_hand_force_n, 2),
               "max_hand_force_n": round(forces.max_hand_force_n, 2),
               "max_environment_force_n": round(forces.max_environment_force_n, 2)}
    if args.json:
        print(json.dumps(figures))
    else:
        for key, value in figures.items():
            print(f"{key:<20} {value}")
    return 0


def _render(args: argparse.Namespace) -> int:
    from sim_bridge.tasks.render import render_task

    path = render_task(args.task, args.out, seed=args.seed, view=args.view, width=args.width, height=args.height,
                       caption=not args.no_caption, solved=args.solved)
    print(path)
    return 0


def _list(args: argparse.Namespace) -> int:
    from sim_bridge.tasks import load_task_config

    for name in TASKS:
        config = load_task_config(name)
        print(f"{name}  max_steps={config.max_steps:<4} {config.instruction}")
    return 0
