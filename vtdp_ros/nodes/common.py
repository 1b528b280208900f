"""Helpers shared by the nodes: contract-typed publishers/subscriptions, stamps, spinning, diagnostics."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from vtdp_ros.graph import lifetime
from vtdp_ros.graph.ros_env import configure_ros_env

configure_ros_env()

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from rclpy.clock import Clock, ClockType  # noqa: E402
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402

from msgs_py.stamps import make_header  # noqa: E402
from msgs_py.topics import DIAGNOSTICS, TopicSpec, qos_profile  # noqa: E402

LEVELS = {
    "ok": DiagnosticStatus.OK,
    "warn": DiagnosticStatus.WARN,
    "error": DiagnosticStatus.ERROR,
    "stale": DiagnosticStatus.STALE,
}


def publisher(node: Node, spec: TopicSpec, qos: str | None = None, deep: bool = False) -> Any:
    """Publisher with the contract's type and QoS.

    ``deep`` (lockstep): stream topics keep a deep reliable history, so a slow reader (recorder,
    evaluator) still gets every sample instead of losing those overwritten in a depth-5 history.
    """
    name = qos or spec.qos
    if deep and name in ("sensor", "state"):
        name = "record"
    return node.create_publisher(spec.msg_class, spec.name, qos_profile(name))


def subscription(
    node: Node, spec: TopicSpec, callback: Callable[[Any], None], qos: str | None = None, raw: bool = False
) -> Any:
    """Subscription with the contract's type and QoS (``qos`` overrides, e.g. 'sensor_latest')."""
    return node.create_subscription(spec.msg_class, spec.name, callback, qos_profile(qos or spec.qos), raw=raw)


def now_ns(node: Node) -> int:
    """The node clock (sim time when use_sim_time is set) in nanoseconds, >= 0."""
    return max(0, int(node.get_clock().now().nanoseconds))


def declare(node: Node, defaults: dict[str, Any]) -> dict[str, Any]:
    """Declare parameters with defaults; return their values."""
    return {name: node.declare_parameter(name, value).value for name, value in defaults.items()}


def diagnostics(node: Node, stamp_ns: int, statuses: Sequence[tuple[str, str, str, dict[str, Any]]]) -> DiagnosticArray:
    """DiagnosticArray from (name, level, message, values) tuples; level in ok/warn/error/stale."""
    msg = DiagnosticArray()
    msg.header = make_header("", stamp_ns)
    for name, level, message, values in statuses:
        msg.status.append(
            DiagnosticStatus(
                level=LEVELS[level],
                name=f"{node.get_name()}: {name}",
                message=message,
                hardware_id=node.get_name(),
                values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
            )
        )
    return msg


def steady_timer(node: Node, period_s: float, callback: Callable[[], None]) -> Any:
    """A timer on the steady clock: it keeps firing when sim time stands still (use_sim_time)."""
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def diagnostics_publisher(node: Node) -> Any:
    return publisher(node, DIAGNOSTICS)


# a node's clean shutdown (close + destroy) gets this long before SIGALRM ends it
SHUTDOWN_DEADLINE_S = int(os.environ.get("VTDP_SHUTDOWN_DEADLINE_S", "15"))


def spin_nodes(nodes: Sequence[Node], threads: int = 1) -> int:
    """Spin nodes in one executor (``threads`` > 1: multi-threaded) until Ctrl-C / SIGTERM; clean shutdown."""
    executor = SingleThreadedExecutor() if threads <= 1 else MultiThreadedExecutor(num_threads=threads)
    for node in nodes:
        executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # SIGINT/SIGTERM shut the context down while a callback was running: its publish or service
        # call fails with "context is invalid". That is the shutdown, not an error.
        if rclpy.ok():
            raise
    finally:
        # Fast DDS 2.14 can deadlock while a DataWriter is destroyed (its timer unregister waits on the PDP
        # mutex; seen once under load, after the launcher had died): the main thread then holds the GIL, so no
        # Python watchdog can run. SIGALRM's default action ends the process in the kernel: shutdown is bounded.
        with contextlib.suppress(ValueError):   # not in the main thread (tests): no alarm
            signal.alarm(SHUTDOWN_DEADLINE_S)
        for node in nodes:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
        with contextlib.suppress(ValueError):
            signal.alarm(0)
    return 0


def run_main(factory: Callable[[], Sequence[Node]], argv: list[str] | None = None, threads: int = 1) -> int:
    """Console-script body: env, rclpy.init with ROS args, build nodes, spin.

    SIGINT/SIGTERM (rclpy's handlers) end the spin and every node is closed and destroyed: exit 0, also
    when the signal arrives while the nodes are being built. A bad parameter or an unusable path while
    building them is one line on stderr and exit 2."""
    configure_ros_env()
    lifetime.die_with_launcher()  # normally armed already by importing vtdp_ros.nodes
    lifetime.default_signals()  # rclpy.init chains its SIGINT/SIGTERM handling onto the defaults
    rclpy.init(args=sys.argv if argv is None else argv)
    try:
        nodes = factory()
    except Exception as error:
        stopped = not rclpy.ok()  # a SIGINT/SIGTERM during startup shut the context down
        rclpy.try_shutdown()
        name = Path(sys.argv[0]).stem
        if stopped:
            print(f"{name}: shutdown requested during startup", file=sys.stderr, flush=True)
            return 0
        if isinstance(error, (ValueError, OSError)):
            print(f"{name}: error: {error}", file=sys.stderr, flush=True)
            return 2
        raise
    return spin_nodes(nodes, threads(nodes) if callable(threads) else threads)
