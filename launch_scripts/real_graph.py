"""Start the non-driver nodes for the real cell (config/graphs/real.yaml) and name every driver topic
(UR driver, realsense-ros, GelSight) that is missing after the startup timeout; keeps running.

    .venv/bin/python launch_scripts/real_graph.py
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from launch_scripts.graph_runner import run_graph  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    return run_graph("config/graphs/real.yaml", argv, drivers_external=True)


if __name__ == "__main__":
    sys.exit(main())
