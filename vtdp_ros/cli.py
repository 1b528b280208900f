"""`vtdp` command line. Each module in vtdp_ros/commands/ contributes one top-level subcommand.

A command module defines ``register(subparsers) -> None`` which adds its parser and sets
``func=callable(args) -> int`` on it. Keeping commands in separate modules lets each part of the
project own its CLI without touching this file.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from vtdp_ros import commands as _commands_pkg


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vtdp", description="VT-DP: gentle manipulation on ROS 2")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for module_info in sorted(pkgutil.iter_modules(_commands_pkg.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{_commands_pkg.__name__}.{module_info.name}")
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as error:
        print(f"vtdp {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
