"""`vtdp skills {train,eval,select,report,handovers}`: SAC-trained force-aware atomic skills."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vtdp_ros import arguments

LEARNED_SKILLS = ["grasp", "rotate", "move", "lateral_move", "horizontal_pull", "open_lid"]
# sim_bridge.skill_envs.families.FAMILIES, spelled out: importing it (pybullet) would slow every vtdp command's start
OBJECT_FAMILIES = ["block", "knob", "handle", "cup"]


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("skills", help="train / evaluate / report the atomic skills")
    sub = parser.add_subparsers(dest="skills_command", required=True)
    for name in ("train", "eval"):
        command = sub.add_parser(name)
        command.add_argument("--skill", required=True, choices=LEARNED_SKILLS)
        command.add_argument("--no-force-penalty", action="store_true", help="the ablation without F_p")
        # train writes checkpoints (a new folder is fine); eval reads them (the folder must exist)
        command.add_argument("--models-dir", default=None,
                             type=arguments.output_dir if name == "train" else arguments.existing_dir)
        command.add_argument("--seed", type=arguments.seed, default=0)
        command.add_argument("--family", default=None, choices=OBJECT_FAMILIES,
                             help="a family expert of the skill (skill_training.yaml family_experts): train / "
                                  "evaluate that policy alone on its family (experts/<family>/)")
    train = sub.choices["train"]
    train.add_argument("--steps", type=arguments.positive_int, default=None,
                       help="total environment steps (default: config)")
    train.add_argument("--no-resume", action="store_true", help="start from scratch even if a checkpoint exists")
    train.set_defaults(func=_train)
    evaluate = sub.choices["eval"]
    evaluate.add_argument("--episodes", type=arguments.positive_int, default=100)
    evaluate.add_argument("--json", action="store_true")
    evaluate.add_argument("--checkpoint", type=arguments.existing_file, default=None, help="evaluate this file instead")
    evaluate.add_argument("--save", action="store_true",
                          help="write eval.json (+ force arrays) into the run folder; default: print only")
    evaluate.add_argument("--reset-option", action="append", default=[], metavar="KEY=VALUE",
                          help="pass to every env reset, e.g. a task's goal: --reset-option angle_rad=-1.8 "
                               "--reset-option object_family=cup --reset-option start_tilt_rad=0 (Rotate at PB's "
                               "pour); a number or a word; the JSON gets \"reset_options\"; not with --save")
    evaluate.set_defaults(func=_eval)
    select = sub.add_parser("select", help="evaluate a run's checkpoints on validation seeds and keep the best as "
                                           "policy.zip (the final one stays as policy_final.zip)")
    select.add_argument("--skill", required=True, choices=LEARNED_SKILLS)
    select.add_argument("--no-force-penalty", action="store_true", help="the ablation without F_p")
    select.add_argument("--models-dir", type=arguments.existing_dir, default=None)
    select.add_argument("--episodes", type=arguments.positive_int, default=20, help="validation episodes each")
    select.add_argument("--seed", type=arguments.seed, default=50,
                        help="validation seed (must not overlap the committed evaluation's seed 0 x 100 episodes)")
    select.add_argument("--json", action="store_true")
    select.add_argument("--family", default=None, choices=OBJECT_FAMILIES,
                        help="select among a family expert's checkpoints (experts/<family>/)")
    select.set_defaults(func=_select)
    report = sub.add_parser("report", help="markdown table + force box plots + learning curves")
    report.add_argument("--models-dir", type=arguments.existing_dir, default=None)
    report.add_argument("--out", type=arguments.output_dir, default="docs/skills")
    report.add_argument("--episodes", type=arguments.positive_int, default=100)
    report.add_argument("--vask-episodes", type=arguments.existing_dir, default=None,
                        help="folder of `vtdp vask run --episodes-out` files named <TASK>_force_penalty.json and "
                             "<TASK>_no_force_penalty.json: adds the long-horizon force figure")
    report.set_defaults(func=_report)
    handovers = sub.add_parser("handovers", help="record the states in which a task's plan hands a held object (the "
                                                 "PB cup, the OP knob) to a skill (a start bank for training: skill "
                                                 "key start_bank)")
    handovers.add_argument("--task", required=True, choices=["PB", "OP"])
    handovers.add_argument("--before", default="rotate", choices=["rotate", "move", "open_lid"],
                           help="record the state at the start of this plan step (OP: open_lid)")
    handovers.add_argument("--episodes", type=arguments.positive_int, default=50)
    handovers.add_argument("--seed", type=arguments.seed, default=0)
    handovers.add_argument("--out", type=Path, required=True, help="the bank file (JSON)")
    handovers.add_argument("--models-dir", type=arguments.existing_dir, default=None,
                           help="the skills that run before the hand-over (default: the committed ones)")
    handovers.add_argument("--json", action="store_true")
    from vtdp_ros.commands.vask import add_endpoint_arguments

    add_endpoint_arguments(handovers)
    handovers.set_defaults(func=_handovers)


def _train(args: argparse.Namespace) -> int:
    from vtdp_ros.skills.train import train_skill

    path = train_skill(args.skill, steps=args.steps, force_penalty=not args.no_force_penalty, seed=args.seed,
                       models_dir=args.models_dir, resume=not args.no_resume, family=args.family)
    print(f"saved {path}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from vtdp_ros.skills.evaluate import evaluate_skill

    options = _reset_options(args.reset_option)
    if options and args.save:
        raise arguments.usage_error("--reset-option evaluates one goal: eval.json holds the randomized "
                                    "evaluation, so it is not written (drop --save)")
    figures = evaluate_skill(args.skill, force_penalty=not args.no_force_penalty, episodes=args.episodes,
                             models_dir=args.models_dir, checkpoint=args.checkpoint, seed=args.seed,
                             save=args.save, reset_options=options, family=args.family)
    if args.json:
        print(json.dumps(figures))
    else:
        for key, value in figures.items():
            print(f"{key:<22} {value}")
    return 0


def _reset_options(items: list[str]) -> dict[str, float | str]:
    """KEY=VALUE pairs: a finite number where the value parses as one, else the word."""
    import math

    options: dict[str, float | str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.isidentifier() or not value:
            raise arguments.usage_error(f"--reset-option {item!r}: expected KEY=VALUE, e.g. angle_rad=-1.8")
        try:
            number = float(value)
        except ValueError:
            options[key] = value
            continue
        if not math.isfinite(number):
            raise arguments.usage_error(f"--reset-option {item!r}: the value must be finite")
        options[key] = number
    return options


def _select(args: argparse.Namespace) -> int:
    from vtdp_ros.skills.select import select_checkpoint

    # a SelectionError (a ValueError) is an expected failure: one line, exit 2 (vtdp_ros.cli)
    selection = select_checkpoint(args.skill, force_penalty=not args.no_force_penalty, models_dir=args.models_dir,
                                  episodes=args.episodes, seed=args.seed, family=args.family)
    if args.json:
        print(json.dumps(selection))
    else:
        for candidate in selection["candidates"]:
            mark = "*" if candidate["steps"] == selection["selected_steps"] else " "
            print(f"{mark} {candidate['steps']:>8} steps  success {candidate['success_rate']:.2f}  "
                  f"stops {candidate['protective_stops']}  hand {candidate['mean_hand_force_n']:.2f} N")
    return 0


def _handovers(args: argparse.Namespace) -> int:
    from vtdp_ros.commands.vask import planner_backend
    from vtdp_ros.planner.knowledge_base import load_vask_config
    from vtdp_ros.skills.handovers import collect_handovers

    with planner_backend(args, load_vask_config()) as backend:
        figures = collect_handovers(args.task, args.before, args.episodes, args.seed, args.out, backend,
                                    args.models_dir)
    print(json.dumps(figures) if args.json else "\n".join(f"{k:<10} {v}" for k, v in figures.items()))
    return 0 if figures["recorded"] else 1


def _report(args: argparse.Namespace) -> int:
    from vtdp_ros.skills.report import write_report

    for path in write_report(args.out, models_dir=args.models_dir, episodes=args.episodes,
                             vask_episodes_dir=args.vask_episodes):
        print(f"wrote {path}")
    return 0
