"""`vtdp pipeline --task T`: datagen -> dataset -> train -> eval for one task with one command.

The paper's claim that a new task needs only the skill library, as a command: every stage calls the existing
implementation (``vtdp datagen`` through its own parser, so its checks and defaults apply; ``build_dataset``;
``train``; ``evaluate``) and writes into one folder::

    <out>/demos/manifest.json      datagen (VASK demos), or `vtdp dataset oracle` with --demos oracle
    <out>/dataset.zarr             vtdp dataset build
    <out>/train/policy.safetensors vtdp policy train
    <out>/eval.json                vtdp policy eval

A stage whose output exists is skipped (resumable: rerun the same command after an interruption; the train stage
resumes its own run), unless ``--force`` redoes it and everything after it. A stage that cannot go on (no kept
demo, say) stops the pipeline with one line naming the stage and why, exit code 1.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from vtdp_ros import arguments

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads (see vtdp_ros/commands/policy.py)

TASKS = ["OS", "OP", "CP", "PB"]
STAGES = ("datagen", "dataset", "train", "eval")


class PipelineStop(Exception):
    """A stage cannot produce its output; the message names the stage and the reason."""

    def __init__(self, stage: str, reason: str) -> None:
        super().__init__(f"stopped at stage '{stage}': {reason}")
        self.stage = stage


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("pipeline", help="datagen -> dataset -> train -> eval for one task (resumable)")
    parser.add_argument("--task", required=True, choices=TASKS)
    parser.add_argument("--out", type=arguments.output_dir, default=None,
                        help="pipeline folder (default: runs/pipeline/<task>)")
    parser.add_argument("--demos", choices=["vask", "oracle"], default="vask",
                        help="vask: `vtdp datagen` with the skill library (the product); oracle: the privileged "
                             "scripted reference (`vtdp dataset oracle`, the oracle_demos baseline's data)")
    parser.add_argument("--episodes", type=arguments.positive_int, default=50, help="demo episodes to record")
    parser.add_argument("--seed", type=arguments.seed, default=0, help="scene seed of the first demo episode")
    parser.add_argument("--planner", default=None,
                        help="datagen's --planner (default: datagen's own default); --demos vask only")
    parser.add_argument("--models-dir", type=arguments.existing_dir, default=None,
                        help="datagen's --models-dir (skill checkpoints; default: models/skills); --demos vask only")
    parser.add_argument("--config", type=arguments.existing_file, default=None,
                        help="policy config (default: config/policy/cpu_vtdp.yaml)")
    parser.add_argument("--method", default=None, help="model variant to train (default: the config's method)")
    parser.add_argument("--epochs", type=arguments.positive_int, default=None, help="override train.epochs")
    parser.add_argument("--device", default="auto", help="cpu, cuda or auto")
    parser.add_argument("--eval-episodes", type=arguments.positive_int, default=30)
    parser.add_argument("--eval-seed", type=arguments.seed, default=1000,
                        help="scene seed of the first evaluation episode (never a demo seed)")
    parser.add_argument("--max-steps", type=arguments.positive_int, default=None,
                        help="control steps per evaluation episode (default: the task's)")
    parser.add_argument("--threads", type=arguments.positive_int, default=1, help="torch threads for the eval")
    parser.add_argument("--force", action="store_true", help="redo every stage, even those whose output exists")
    parser.add_argument("--no-progress", action="store_true", help="no tqdm bar while training")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    parser.set_defaults(func=_pipeline)


def _pipeline(args: argparse.Namespace) -> int:
    try:
        summary = run_pipeline(args)
    except PipelineStop as stop:
        print(f"vtdp pipeline: {stop}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(summary))
    else:
        for stage in STAGES:
            info = summary["stages"][stage]
            print(f"{stage:<8} {info['status']:<8} {info.get('output', '')}")
        ev = summary["eval"]
        print(f"eval     success {ev['success_rate']} over {ev['episodes']} episode(s), protective stops "
              f"{ev['protective_stops']}, contact force {ev['avg_contact_force_n']} N")
    return 0


def run_pipeline(args: argparse.Namespace) -> dict[str, Any]:
    """The four stages in order; returns {"task", "out", "stages": {stage: {"status", "output", ...}}, "eval"}."""
    from sim_bridge.config import config_dir
    from vtdp_ros.eval.closed_loop import DEMO_SEEDS
    from vtdp_ros.policy.policy import model_method

    out = Path(args.out) if args.out is not None else Path("runs/pipeline") / args.task
    method = args.method or None
    config_path = Path(args.config) if args.config is not None else config_dir() / "policy" / "cpu_vtdp.yaml"
    demo_seeds = range(args.seed, args.seed + args.episodes)
    eval_seeds = range(args.eval_seed, args.eval_seed + args.eval_episodes)
    # the checks of every stage before the first one runs: an hour of datagen must not end in a usage error
    if args.demos == "oracle" and (args.planner is not None or args.models_dir is not None):
        raise arguments.usage_error("--planner and --models-dir apply to --demos vask only")
    overlap = sorted((set(demo_seeds) | set(DEMO_SEEDS)) & set(eval_seeds))
    if overlap:
        raise arguments.usage_error(f"--eval-seed {args.eval_seed}: evaluation seeds {overlap[0]}..{overlap[-1]} "
                                    f"overlap the demo seeds; use --eval-seed >= "
                                    f"{max(DEMO_SEEDS.stop, demo_seeds.stop)}")
    from vtdp_ros.policy.config import load_policy_config

    config = load_policy_config(config_path, method)
    model_method(config.method)
    eval_method = "oracle_demos" if args.demos == "oracle" else config.method
    if args.demos == "oracle" and config.method != "vtdp":
        raise arguments.usage_error(f"--demos oracle trains the oracle_demos baseline, a vtdp model; "
                                    f"got method {config.method}")
    device = _device(args.device)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"datagen": out / "demos" / "manifest.json", "dataset": out / "dataset.zarr",
             "train": out / "train" / "policy.safetensors", "eval": out / "eval.json"}
    folders = {"datagen": out / "demos", "dataset": out / "dataset.zarr", "train": out / "train",
               "eval": out / "eval.json"}
    stages: dict[str, dict[str, Any]] = {}
    redo = bool(args.force)
    for stage in STAGES:
        if _complete(stage, paths[stage], args) and not redo:
            stages[stage] = {"status": "skipped", "output": str(paths[stage]), "reason": "output exists"}
            continue
        upstream_ran, redo = redo, True  # a stage that runs makes every later output stale
        # an interrupted datagen (manifest with fewer episodes) and a partial train run are resumed, not redone;
        # never after an earlier stage ran again (the partial run would continue on the old data)
        resumable = not upstream_ran and (stage == "train" or (stage == "datagen" and args.demos == "vask"
                                                               and paths[stage].exists()))
        if folders[stage].exists() and (args.force or not resumable):
            _remove(folders[stage])
        started = time.perf_counter()
        try:
            if stage == "datagen":
                info = _datagen(args, folders["datagen"], resume=folders["datagen"].exists())
            elif stage == "dataset":
                info = _dataset(paths["datagen"], paths["dataset"], args)
            elif stage == "train":
                info = _train(config, paths["dataset"], folders["train"], device, args)
            else:
                info = _eval(args, eval_method, paths["train"], paths["eval"])
        except ValueError as error:  # the project's typed errors (DatasetError, CheckpointError, ...): say where
            raise PipelineStop(stage, " ".join(str(error).split())) from error
        stages[stage] = {"status": "ran", "output": str(paths[stage]),
                         "seconds": round(time.perf_counter() - started, 1), **info}
    figures = json.loads(paths["eval"].read_text())
    return {"task": args.task, "out": str(out), "demos": args.demos, "method": eval_method, "stages": stages,
            "eval": {k: figures.get(k) for k in ("episodes", "success_rate", "avg_success_path_length",
                                                 "avg_contact_force_n", "avg_hand_force_n", "protective_stops",
                                                 "inference_hz")}}


def _device(name: str) -> str:
    from vtdp_ros.commands.policy import _device as policy_device

    return policy_device(name)


def _complete(stage: str, path: Path, args: argparse.Namespace) -> bool:
    """A stage's output exists whole (datagen: its manifest lists every requested episode)."""
    if not path.exists():
        return False
    if stage == "datagen":
        return _manifest_counts(path)["episodes"] >= args.episodes
    return True


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    else:
        path.unlink()


def _manifest_counts(manifest: Path) -> dict[str, Any]:
    data = json.loads(manifest.read_text())
    episodes = data.get("episodes", []) if isinstance(data, dict) else []
    rejected: dict[str, int] = {}
    for entry in episodes:
        if isinstance(entry, dict) and not entry.get("kept"):
            reason = str(entry.get("reject_reason") or "unknown")
            rejected[reason] = rejected.get(reason, 0) + 1
    kept = sum(1 for e in episodes if isinstance(e, dict) and e.get("kept"))
    return {"episodes": len(episodes), "kept": kept, "rejected": rejected}


def _datagen(args: argparse.Namespace, folder: Path, resume: bool) -> dict[str, Any]:
    if args.demos == "oracle":
        from vtdp_ros.policy.oracle import generate_oracle_demos

        generate_oracle_demos(args.task, args.episodes, args.seed, folder)
    else:
        from vtdp_ros.cli import build_parser

        argv = ["datagen", "--task", args.task, "--episodes", str(args.episodes), "--seed", str(args.seed),
                "--out", str(folder), "--json"]
        if args.planner:
            argv += ["--planner", args.planner]
        if args.models_dir is not None:
            argv += ["--models-dir", str(args.models_dir)]
        if resume:
            argv.append("--resume")
        parsed = build_parser().parse_args(argv)
        with contextlib.redirect_stdout(sys.stderr):  # its figures: stdout stays the pipeline's own
            code = int(parsed.func(parsed) or 0)
        if code != 0:  # a rerun resumes from the manifest (it lists only finished episodes as such)
            raise PipelineStop("datagen", f"vtdp datagen exited with code {code} (its error is printed above)")
    counts = _manifest_counts(folder / "manifest.json")
    return counts


def _dataset(manifest: Path, out: Path, args: argparse.Namespace) -> dict[str, Any]:
    from vtdp_ros.policy.dataset import build_dataset

    counts = _manifest_counts(manifest)
    if counts["kept"] == 0:
        rejected = ", ".join(f"{k} x{v}" for k, v in sorted(counts["rejected"].items())) or "none recorded"
        hint = " (try --demos oracle to exercise the later stages, or more --episodes)" if args.demos == "vask" else ""
        raise PipelineStop("dataset", f"{manifest} has 0 kept demos of {counts['episodes']} episode(s) "
                                      f"(rejected: {rejected}): nothing to train on{hint}")
    partial = out.with_name(out.name + ".partial")
    if partial.exists():
        _remove(partial)
    summary = build_dataset(manifest, partial)
    partial.rename(out)  # whole or absent: a killed build leaves nothing that a rerun would skip
    return {"episodes": summary.get("episodes"), "steps": summary.get("steps")}


def _train(config: Any, data: Path, folder: Path, device: str, args: argparse.Namespace) -> dict[str, Any]:
    from vtdp_ros.policy.train import train

    summary = train(config, data, folder, device, args.epochs, progress=not args.no_progress,
                    log=lambda *a: print(*a, file=sys.stderr))
    return {k: summary.get(k) for k in ("method", "params", "epochs", "final_train_loss", "final_val_loss")
            if k in summary}


def _eval(args: argparse.Namespace, method: str, checkpoint: Path, out: Path) -> dict[str, Any]:
    from vtdp_ros.eval.closed_loop import evaluate

    figures = evaluate(args.task, method, checkpoint, args.eval_episodes, args.eval_seed, args.max_steps,
                       args.threads)
    figures["checkpoint"] = str(checkpoint)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(figures) + "\n")
    tmp.replace(out)  # whole or absent: a killed eval leaves no eval.json that a rerun would skip
    return {"success_rate": figures["success_rate"]}
