"""`vtdp dataset build`: the kept VASK demo bags of a datagen manifest -> a DP3-style zarr replay buffer.
`vtdp dataset oracle`: demos of the privileged scripted reference (the oracle_demos baseline's data source)."""

from __future__ import annotations

import argparse
import json

from vtdp_ros import arguments


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("dataset", help="policy datasets from recorded demos")
    sub = parser.add_subparsers(dest="dataset_command", required=True)
    build = sub.add_parser("build", help="kept bags of a manifest -> zarr (data/point_cloud, data/action, ...)")
    build.add_argument("--manifest", type=arguments.existing_file, required=True, help="datagen manifest.json")
    build.add_argument("--out", type=arguments.output_dir, required=True, help="new zarr store, e.g. data/OS.zarr")
    build.add_argument("--limit", type=arguments.positive_int, default=None, help="only the first N kept episodes")
    build.add_argument("--json", action="store_true", help="print one JSON object")
    build.set_defaults(func=_build)
    oracle = sub.add_parser("oracle", help="record demos of the privileged scripted reference (oracle_demos baseline)")
    oracle.add_argument("--task", required=True, choices=["OS", "OP", "CP", "PB"])
    oracle.add_argument("--episodes", type=arguments.positive_int, default=50)
    oracle.add_argument("--seed", type=arguments.seed, default=0,
                        help="scene seed of the first episode (episode i: seed + i)")
    oracle.add_argument("--out", type=arguments.output_dir, required=True, help="bag folder, e.g. episodes_oracle/OS")
    oracle.add_argument("--force-filter", action="store_true", help="also apply datagen's contact-force filter")
    oracle.add_argument("--json", action="store_true", help="print one JSON object")
    oracle.set_defaults(func=_oracle)


def _oracle(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from vtdp_ros.policy.oracle import generate_oracle_demos

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    figures = generate_oracle_demos(args.task, args.episodes, args.seed, args.out,
                                    lambda r: tqdm(r, desc=f"oracle {args.task}"), args.force_filter)
    print(json.dumps(figures) if args.json else f"{figures['kept']}/{args.episodes} kept -> {figures['manifest']}")
    return 0


def _build(args: argparse.Namespace) -> int:
    import time

    from vtdp_ros.policy.dataset import build_dataset

    started = time.perf_counter()
    summary = build_dataset(args.manifest, args.out, args.limit)
    summary["seconds"] = round(time.perf_counter() - started, 2)
    summary["out"] = str(args.out)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{summary['episodes']} episodes, {summary['steps']} steps -> {args.out} ({summary['seconds']} s)")
    return 0
