"""Start the real cell's graph (config/graphs/real.yaml): our driver nodes or the vendors' (``--drivers``), the
safety node, twin merger, recorder and planner; name every driver topic that is missing after the startup
timeout and keep running (a vendor driver started later is picked up).

    .venv/bin/python launch_scripts/real_graph.py                       # drivers: real.yaml's default (ours)
    .venv/bin/python launch_scripts/real_graph.py --drivers vendor      # UR driver + MoveIt Servo, realsense-ros
    ros2 run vtdp_ros real_graph --drivers ours --viewer                # installed; + Foxglove on 127.0.0.1:8765
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from launch_scripts.graph_runner import run_graph  # noqa: E402
from sim_bridge.validation import ConfigError  # noqa: E402

VIEWER = {"name": "viewer", "node": "viewer_node", "required": False}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--drivers", choices=["ours", "vendor"], default=None,
                        help="ours: ur_rtde_node + realsense_node; vendor: Universal_Robots_ROS2_Driver (+ MoveIt "
                             "Servo) and realsense-ros, started outside (default: the graph file's drivers.default)")
    parser.add_argument("--viewer", action="store_true", help="also start viewer_node (Foxglove, 127.0.0.1:8765)")


def adjust(config, args: argparse.Namespace):  # noqa: ANN001, ANN201 - GraphConfig in, GraphConfig out
    """The graph with the chosen drivers (vtdp_ros.graph.drivers) and, with --viewer, the viewer node."""
    import dataclasses

    from vtdp_ros.graph.config import ProcessConfig
    from vtdp_ros.graph.drivers import apply_drivers

    config = apply_drivers(config, args.drivers)
    print(f"[graph] DRIVERS {config.drivers_mode or 'none'}", flush=True)
    if args.viewer and all(p.name != VIEWER["name"] for p in config.processes):
        config = dataclasses.replace(config, processes=[*config.processes, ProcessConfig(**VIEWER)])
    return config


def main(argv: list[str] | None = None) -> int:
    try:
        return run_graph("config/graphs/real.yaml", argv, drivers_external=True, add_arguments=add_arguments,
                         adjust=adjust)
    except ConfigError as error:  # a bad graph file or driver switch: one line, as every other entry point
        print(f"real_graph: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
