"""Shared body of the launch scripts: start a graph's processes, wait for its topics, supervise.

Prints machine-readable lines on stdout:
  ``[graph] READY <n> topics``                 every expected topic is alive
  ``[graph] MISSING <topic> (<type>)``         an expected topic is not alive at the deadline
  ``[graph] DIED <process> exit=<code>``       a process ended on its own
  ``[graph] SHUTDOWN <reason>``                the launcher is stopping everything
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from vtdp_ros.graph.config import GraphConfig, load_graph, ros_params_yaml  # noqa: E402
from vtdp_ros.graph.ros_env import configure_ros_env  # noqa: E402
from vtdp_ros.graph.supervisor import Supervisor  # noqa: E402


def say(line: str) -> None:
    print(f"[graph] {line}", flush=True)


def parse_args(default_config: str, argv: list[str] | None,
               add_arguments: Callable[[argparse.ArgumentParser], None] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    if add_arguments is not None:  # a launch script's own options (real_graph.py: --drivers, --viewer)
        add_arguments(parser)
    parser.add_argument("--config", default=default_config, help="graph YAML (config/graphs/*.yaml)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NODE.PARAM=YAML",
        help="override a node parameter, e.g. sim_robot.mode=lockstep",
    )
    parser.add_argument("--startup-timeout-s", type=float, default=None)
    parser.add_argument("--exit-when-ready", action="store_true", help="stop the graph once it is up (smoke test)")
    return parser.parse_args(argv)


def apply_overrides(config: GraphConfig, overrides: list[str]) -> dict:
    import yaml

    parameters = {node: dict(values) for node, values in config.parameters.items()}
    for item in overrides:
        key, _, value = item.partition("=")
        node, _, param = key.partition(".")
        if not node or not param or not _:
            raise SystemExit(f"--set expects NODE.PARAM=VALUE, got {item!r}")
        parameters.setdefault(node, {})[param] = yaml.safe_load(value)
    return parameters


class _IdleProbe:
    """Stands in for the closed TopicProbe after READY."""

    def spin_once(self, timeout_s: float) -> None:
        time.sleep(timeout_s)

    def close(self) -> None:
        pass


def run_graph(default_config: str, argv: list[str] | None = None, drivers_external: bool = False,
              add_arguments: Callable[[argparse.ArgumentParser], None] | None = None,
              adjust: Callable[[GraphConfig, argparse.Namespace], GraphConfig] | None = None) -> int:
    args = parse_args(default_config, argv, add_arguments)
    config = load_graph(args.config)
    if adjust is not None:  # e.g. the driver switch of real_graph.py, before anything starts
        config = adjust(config, args)
    configure_ros_env(config.ros_env)  # before rclpy is imported (probe below)
    from launch_scripts.topic_probe import TopicProbe
    from msgs_py.topics import GROUPS

    parameters = apply_overrides(config, args.set)
    stopping = {"reason": None}

    def on_signal(signum: int, _frame: object) -> None:
        stopping["reason"] = signal.Signals(signum).name

    # before the temp folder exists: a SIGTERM from here on still runs the cleanup below
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    remove_stale_params_dirs()
    params_dir = Path(tempfile.mkdtemp(prefix=f"{PARAMS_PREFIX}{os.getpid()}_"))
    supervisor = Supervisor()
    probe = None
    code = 0
    try:
        params_file = params_dir / "params.yaml"
        params_file.write_text(ros_params_yaml(parameters))
        expect = [spec for group in config.expect_groups for spec in GROUPS[group]]
        drivers = [spec for group in config.driver_groups for spec in GROUPS[group]]
        probe = TopicProbe(
            expect + drivers, require_messages=bool(parameters.get("launcher", {}).get("require_messages", True))
        )
        for process in config.processes:
            if stopping["reason"] is not None:
                break
            supervisor.start(process, params_file)
            say(f"STARTED {process.name} pid={supervisor.children[-1].proc.pid}")
        timeout_s = args.startup_timeout_s if args.startup_timeout_s is not None else config.startup_timeout_s
        deadline, ready = time.monotonic() + timeout_s, False
        while stopping["reason"] is None:
            probe.spin_once(0.1)
            dead = supervisor.newly_dead()
            if dead:
                required = False
                for child in dead:
                    say(f"DIED {child.config.name} exit={child.proc.returncode}")
                    required |= child.config.required
                if required:
                    code = 1
                    # let consumers' watchdogs notice and report before the rest goes down
                    end = time.monotonic() + config.death_report_grace_s
                    while time.monotonic() < end and stopping["reason"] is None:
                        probe.spin_once(0.1)
                    stopping["reason"] = "required process died"
                    break
            if not ready and probe.all_alive():
                ready = True
                say(f"READY {len(probe.specs)} topics")
                probe.close()  # stop receiving the heavy streams; from here on only processes are watched
                probe = _IdleProbe()
                if args.exit_when_ready:
                    stopping["reason"] = "exit-when-ready"
            elif not ready and time.monotonic() > deadline:
                for spec in probe.missing():
                    kind = "driver topic" if spec in drivers else "topic"
                    say(f"MISSING {spec.name} ({spec.msg_type}) {kind}")
                if not drivers_external:
                    code = 2
                    stopping["reason"] = "startup timeout"
                else:
                    deadline = float("inf")  # report once; keep the non-driver nodes running
    finally:
        say(f"SHUTDOWN {stopping['reason']}")
        try:
            supervisor.shutdown(config.shutdown_grace_s)
            if probe is not None:
                probe.close()
        finally:
            shutil.rmtree(params_dir, ignore_errors=True)
    return code


PARAMS_PREFIX = "vtdp_graph_"


def remove_stale_params_dirs(root: Path | None = None) -> list[Path]:
    """Parameter folders of launchers that are gone (``vtdp_graph_<pid>_*``: a kill -9 skips the cleanup)."""
    removed = []
    for path in Path(root or tempfile.gettempdir()).glob(f"{PARAMS_PREFIX}*_*"):
        pid = path.name[len(PARAMS_PREFIX):].split("_", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid() or not path.is_dir():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
        except PermissionError:
            pass  # another user's live launcher
    return removed


if __name__ == "__main__":
    sys.exit(run_graph(os.environ.get("VTDP_GRAPH", "config/graphs/sim.yaml")))
