"""`vtdp dataset build`: the kept VASK demo bags of a datagen manifest -> a DP3-style zarr replay buffer."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("dataset", help="policy datasets from recorded demos")
    sub = parser.add_subparsers(dest="dataset_command", required=True)
    build = sub.add_parser("build", help="kept bags of a manifest -> zarr (data/point_cloud, data/action, ...)")
    build.add_argument("--manifest", type=Path, required=True, help="datagen manifest.json")
    build.add_argument("--out", type=Path, required=True, help="new zarr store, e.g. data/OS.zarr")
    build.add_argument("--limit", type=int, default=None, help="only the first N kept episodes")
    build.add_argument("--json", action="store_true", help="print one JSON object")
    build.set_defaults(func=_build)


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
