"""`vtdp resources [--json]`: where config/, models/ and launch_scripts/ are read from (sim_bridge.resources),
and every place that was searched; exit 2 when one of them is found nowhere."""

from __future__ import annotations

import argparse
import json


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("resources", help="where config, models and launch scripts are found")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from sim_bridge import resources

    report = resources.describe()
    if args.json:
        # "code": where the running sim_bridge was imported from (an install or the checkout)
        print(json.dumps({"code": str(resources.SOURCE_ROOT), **report}, indent=1))
    else:
        for kind, entry in report.items():
            print(f"{kind}: {entry['path']} ({entry['source']})" if entry["path"] else f"{kind}: {entry['error']}")
    return 0 if all(entry["path"] for entry in report.values()) else 2
