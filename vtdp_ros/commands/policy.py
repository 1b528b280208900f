"""`vtdp policy {train,eval}`: train a diffusion policy on a zarr dataset; evaluate it closed loop in-process."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from vtdp_ros import arguments

# torch's OpenMP threads wait passively: spinning threads collapse on this shared 2-core machine (see
# vtdp_ros/bench/policy_bench.py). Set before torch is first imported (the CLI imports commands first).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

TASKS = ["OS", "OP", "CP", "PB"]


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("policy", help="VT-DP: train and evaluate diffusion policies")
    sub = parser.add_subparsers(dest="policy_command", required=True)

    train = sub.add_parser("train", help="train (or resume) a policy on a zarr dataset")
    train.add_argument("--config", type=arguments.existing_file, required=True, help="config/policy/*.yaml")
    train.add_argument("--data", type=arguments.existing_dir, required=True, help="zarr dataset (vtdp dataset build)")
    train.add_argument("--out", type=arguments.output_dir, required=True,
                       help="run folder (resumes from its latest checkpoint)")
    train.add_argument("--method", default=None, help="override the config's method (vtdp, dp3, rgb_tactile, rgb)")
    train.add_argument("--device", default="auto", help="cpu, cuda or auto")
    train.add_argument("--epochs", type=arguments.positive_int, default=None, help="override train.epochs")
    train.add_argument("--no-progress", action="store_true", help="no tqdm bar (logs only)")
    train.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    train.set_defaults(func=_train)

    ev = sub.add_parser("eval", help="closed-loop evaluation in the PyBullet task scene (in-process)")
    ev.add_argument("--task", required=True, choices=TASKS)
    ev.add_argument("--method", required=True, help="vtdp, dp3, rgb_tactile, rgb or oracle_demos (label)")
    ev.add_argument("--checkpoint", type=arguments.existing_file, required=True, help="policy .safetensors")
    ev.add_argument("--episodes", type=arguments.positive_int, default=30)
    ev.add_argument("--seed", type=arguments.seed, default=1000, help="scene seed of episode 0 (episode i: seed + i)")
    ev.add_argument("--max-steps", type=arguments.positive_int, default=None,
                    help="control steps per episode (default: task's)")
    ev.add_argument("--threads", type=arguments.positive_int, default=2, help="torch threads (per worker)")
    ev.add_argument("--n-action-steps", type=arguments.positive_int, default=None,
                    help="actions executed of each predicted chunk (default: the checkpoint's; 1..its predicted "
                         "actions; in-process only)")
    ev.add_argument("--temporal-ensemble", type=_temporal_ensemble, default="checkpoint", metavar="M|off",
                    help="execute each step's weighted mean over every prediction that covers it (ACT's temporal "
                         "ensembling, weight exp(-M*i), i = 0 the oldest; predictions as often as without); off: "
                         "each chunk's own actions (default: the checkpoint's config.temporal_ensemble; in-process "
                         "only)")
    ev.add_argument("--workers", type=arguments.positive_int, default=1,
                    help="processes sharing the episodes (same results)")
    ev.add_argument("--via", choices=["inprocess", "graph"], default="inprocess",
                    help="inprocess: fast path in this process; graph: policy_node drives the lockstep sim graph "
                         "(config/graphs/sim_policy.yaml) over DDS")
    ev.add_argument("--perturb", action="store_true",
                    help="robustness run: object poses and sizes drawn from widened/shifted task ranges and extra "
                         "sensor noise (config/policy/perturb.yaml); the JSON adds \"perturbation\" (in-process only)")
    ev.add_argument("--perturb-config", type=arguments.existing_file, default=None,
                    help="perturbation settings (default: config/policy/perturb.yaml); implies --perturb")
    ev.add_argument("--save", action="store_true",
                    help="also write the JSON to <results-dir>/<task>/<method>.json (<method>_perturbed.json with "
                         "--perturb), where `vtdp policy report` reads it; without --save nothing is written")
    ev.add_argument("--results-dir", type=arguments.output_dir, default=Path("results/policy"),
                    help="folder for --save (default: results/policy)")
    ev.add_argument("--json", action="store_true", help="print one JSON object")
    ev.set_defaults(func=_eval)

    infer = sub.add_parser("set-inference", help="a copy of a checkpoint with other inference settings (same "
                                                 "weights, normalizer and training info)")
    infer.add_argument("--checkpoint", type=arguments.existing_file, required=True, help="policy .safetensors")
    infer.add_argument("--out", type=arguments.output_file, required=True, help="the new .safetensors (+ its .json)")
    infer.add_argument("--temporal-ensemble", type=_temporal_ensemble, required=True, metavar="M|off",
                       help="config.temporal_ensemble of the copy: the weight decay M >= 0, or off")
    infer.set_defaults(func=_set_inference)

    report = sub.add_parser("report", help="the paper's Tables 3 and 4 beside ours (markdown) and plots, from "
                                           "saved eval JSONs")
    report.add_argument("--results", type=arguments.existing_dir, default=Path("results/policy"),
                        help="folder of <task>/<method>.json files (`vtdp policy eval ... --save`)")
    report.add_argument("--out", type=arguments.output_dir, default=None,
                        help="where report.md, success.png and contact_forces.png go (default: --results)")
    report.add_argument("--vlm-planning", type=arguments.existing_file, action="append", default=None,
                        metavar="FILE", help="`vtdp vask run --mode waypoints --json` output for Table 4's VLM "
                                             "Planning row (repeat per task; default: "
                                             "<results>/<task>/vlm_planning.json)")
    report.add_argument("--json", action="store_true", help="print one JSON object")
    report.set_defaults(func=_report)


def _temporal_ensemble(text: str) -> float | str | None:
    """``off`` -> None; ``checkpoint`` (the default) -> the checkpoint's setting; otherwise the weight decay, a
    finite number >= 0, by the rule policy_node's parameter follows. (argparse passes a string default through
    this too.)"""
    from vtdp_ros.policy.runner import temporal_ensemble_setting

    try:
        return temporal_ensemble_setting(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _set_inference(args: argparse.Namespace) -> int:
    from vtdp_ros.policy.checkpoint import write_inference_settings

    if Path(args.out).resolve() == Path(args.checkpoint).resolve():
        raise ValueError("--out must differ from --checkpoint (the source is never overwritten)")
    if args.temporal_ensemble == "checkpoint":
        raise ValueError("--temporal-ensemble: give the new setting, a weight decay M >= 0 or off")
    path = write_inference_settings(args.checkpoint, args.out, temporal_ensemble=args.temporal_ensemble)
    print(f"{path}: temporal_ensemble {args.temporal_ensemble} (weights of {args.checkpoint})")
    return 0


def _device(name: str) -> str:
    import torch

    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name not in ("cpu", "cuda"):
        raise ValueError(f"--device must be cpu, cuda or auto, got {name!r}")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda: CUDA is not available here")
    return name


def _train(args: argparse.Namespace) -> int:
    from vtdp_ros.policy.config import load_policy_config
    from vtdp_ros.policy.train import train

    config = load_policy_config(args.config, args.method)
    summary = train(config, args.data, args.out, _device(args.device), args.epochs, progress=not args.no_progress)
    print(json.dumps(summary) if args.json else f"done: {summary}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from vtdp_ros.eval.closed_loop import evaluate

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    from vtdp_ros.policy.policy import model_method

    model_method(args.method)  # an unknown method is one line before anything runs (and never a file name)
    perturb = bool(getattr(args, "perturb", False) or getattr(args, "perturb_config", None))
    perturbation = None
    if perturb:
        from vtdp_ros.eval.perturbation import load_perturbation

        perturbation = load_perturbation(args.perturb_config)
    save_path = None
    if getattr(args, "save", False):
        save_path = result_path(args.results_dir, args.task, args.method, perturb)
        arguments.check_output_file(save_path, "--save")  # before the evaluation runs, not after
    if getattr(args, "via", "inprocess") == "graph":
        from vtdp_ros.eval.graph_eval import evaluate_graph

        if args.workers != 1:
            raise ValueError("--via graph runs one graph: --workers must be 1")
        if perturb:
            raise ValueError("--perturb runs in-process only: drop --via graph")
        if getattr(args, "n_action_steps", None) is not None:
            raise ValueError("--n-action-steps runs in-process only: drop --via graph")
        if getattr(args, "temporal_ensemble", "checkpoint") != "checkpoint":
            raise ValueError("--temporal-ensemble runs in-process only: drop --via graph")
        figures = evaluate_graph(args.task, args.method, args.checkpoint, args.episodes, args.seed, args.max_steps,
                                 args.threads)
    else:
        figures = evaluate(args.task, args.method, args.checkpoint, args.episodes, args.seed, args.max_steps,
                           args.threads, args.workers, perturbation, getattr(args, "n_action_steps", None),
                           getattr(args, "temporal_ensemble", "checkpoint"))
    if save_path is not None:
        figures["checkpoint"] = str(args.checkpoint)
        save_path.parent.mkdir(parents=True, exist_ok=True)
        save_path.write_text(json.dumps(figures) + "\n")
    if args.json:
        print(json.dumps(figures))
    else:
        for key, value in figures.items():
            print(f"{key:<24} {value}")
    return 0


def result_path(results_dir: Path, task: str, method: str, perturbed: bool = False) -> Path:
    """Where ``--save`` writes an eval JSON and `vtdp policy report` looks for it."""
    return Path(results_dir) / task / f"{method}{'_perturbed' if perturbed else ''}.json"


def _report(args: argparse.Namespace) -> int:
    from vtdp_ros.policy.report import write_report

    summary = write_report(args.results, args.out, args.vlm_planning)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{summary['report']} ({', '.join(summary['plots'])})")
    return 0
