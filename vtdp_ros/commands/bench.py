"""`vtdp bench {sim,msgs,graph,policy}`: benchmarks that print their figures (JSON with --json).

Each benchmark lives in vtdp_ros/bench/<name>_bench.py and exposes ``add_arguments(parser)`` and
``run(args) -> dict``; this module only wires them into the CLI.
"""

from __future__ import annotations

import argparse
import importlib
import json

BENCHMARKS = {
    "sim": "vtdp_ros.bench.sim_bench",
    "msgs": "vtdp_ros.bench.msgs_bench",
    "graph": "vtdp_ros.bench.graph_bench",
    "policy": "vtdp_ros.bench.policy_bench",
}


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("bench", help="run a benchmark and print its figures")
    bench_subparsers = parser.add_subparsers(dest="benchmark", required=True)
    for name, module_path in BENCHMARKS.items():
        sub = bench_subparsers.add_parser(name, help=f"{name} benchmark")
        sub.add_argument("--json", action="store_true", help="print one JSON object")
        sub.set_defaults(func=_run, module_path=module_path)
        try:
            module = importlib.import_module(module_path)
        except ModuleNotFoundError:
            continue  # benchmark not built yet; running it reports that clearly
        if hasattr(module, "add_arguments"):
            module.add_arguments(sub)


def _run(args: argparse.Namespace) -> int:
    module = importlib.import_module(args.module_path)
    figures = module.run(args)
    if args.json:
        print(json.dumps(figures))
    else:
        width = max(len(k) for k in figures)
        for key, value in figures.items():
            print(f"{key:<{width}}  {value}")
    return 0
