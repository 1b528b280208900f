"""Start the simulated graph (config/graphs/sim.yaml by default; --config for another), wait until
every expected topic is alive, supervise; Ctrl-C or a dying required node stops everything.

    .venv/bin/python launch_scripts/sim_graph.py [--config config/graphs/sim_lockstep.yaml]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from launch_scripts.graph_runner import run_graph  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    return run_graph("config/graphs/sim.yaml", argv)


if __name__ == "__main__":
    sys.exit(main())
