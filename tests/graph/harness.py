"""Test harness for the real graph: a launcher subprocess with line capture, and an rclpy probe node."""

from __future__ import annotations

import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor

from msgs_py.topics import TopicSpec, qos_profile

REPO = Path(__file__).resolve().parents[2]


class Launcher:
    """launch_scripts/sim_graph.py in its own process group; stdout lines are collected."""

    def __init__(
        self,
        group: Any,
        config: str,
        overrides: list[str] | None = None,
        script: str = "sim_graph.py",
        extra_args: list[str] | None = None,
    ) -> None:
        argv = [sys.executable, "-u", str(REPO / "launch_scripts" / script), "--config", config, *(extra_args or [])]
        for item in overrides or []:
            argv += ["--set", item]
        self.proc: subprocess.Popen = group.start(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self._queue: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            self._queue.put(line.rstrip())

    def wait_line(self, pattern: str, timeout_s: float) -> re.Match | None:
        """First captured line matching ``pattern`` (regex), waiting up to ``timeout_s``."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        for line in list(self.lines):
            if match := regex.search(line):
                return match
        while time.monotonic() < deadline:
            try:
                line = self._queue.get(timeout=0.1)
            except queue.Empty:
                continue
            if match := regex.search(line):
                return match
        return None

    def pid_of(self, process: str) -> int:
        match = self.wait_line(rf"\[graph\] STARTED {process} pid=(\d+)", 10)
        assert match, f"launcher never started {process}: {self.lines[-20:]}"
        return int(match.group(1))

    def kill_process(self, process: str) -> None:
        os.killpg(self.pid_of(process), signal.SIGKILL)


class Probe:
    """An rclpy node in the test process recording typed messages per topic."""

    def __init__(self, name: str = "test_probe") -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.messages: dict[str, list[Any]] = defaultdict(list)
        self.arrivals: dict[str, list[float]] = defaultdict(list)
        self.headers: dict[str, list[tuple[int, str]]] = defaultdict(list)

    def listen(self, spec: TopicSpec, qos: str | None = None, keep: bool = True) -> None:
        def callback(msg: Any) -> None:
            self.arrivals[spec.name].append(time.monotonic())
            if keep:
                self.messages[spec.name].append(msg)

        self.node.create_subscription(spec.msg_class, spec.name, callback, qos_profile(qos or spec.qos))

    def collect_headers(self, spec: TopicSpec, qos: str = "record") -> Any:
        """Keep (stamp_ns, frame_id) of every message (raw; only the header is parsed) in ``headers``."""
        from msgs_py.stamps import header_from_cdr

        def callback(data: bytes) -> None:
            self.headers[spec.name].append(header_from_cdr(data))

        return self.node.create_subscription(spec.msg_class, spec.name, callback, qos_profile(qos), raw=True)

    def wait_matched(self, subscriptions: list[Any], timeout_s: float = 20.0) -> bool:
        """Until every subscription sees a publisher (then a moment for the publishers' side)."""
        done = self.spin_until(lambda: all(s.get_publisher_count() > 0 for s in subscriptions), timeout_s)
        self.spin_for(0.5)
        return done

    def publisher(self, spec: TopicSpec, wait_for_subscribers_s: float = 10.0,
                  subscriber_nodes: tuple[str, ...] = ()) -> Any:
        """Publisher; waits until a subscriber has matched, so the first message is not lost.

        With subscriber_nodes it waits for those nodes' subscriptions: when this probe also listens to
        the topic, its own subscription matches at once and "any subscriber" says nothing.
        """
        pub = self.node.create_publisher(spec.msg_class, spec.name, qos_profile(spec.qos))

        def matched() -> bool:
            if not subscriber_nodes:
                return pub.get_subscription_count() > 0
            infos = self.node.get_subscriptions_info_by_topic(spec.name)
            # graph discovery and the publisher's own matching are separate; require both
            return (set(subscriber_nodes) <= {info.node_name for info in infos}
                    and pub.get_subscription_count() >= len(infos))
        self.spin_until(matched, wait_for_subscribers_s)
        self.spin_for(0.2)  # matching is seen on this side first; give the other side a moment
        return pub

    def spin_until(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return condition()

    def spin_for(self, duration_s: float) -> None:
        self.spin_until(lambda: False, duration_s)

    def clear(self) -> None:
        self.messages.clear()
        self.arrivals.clear()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def set_remote_parameters(probe: Probe, node_name: str, values: dict[str, Any], timeout_s: float = 10.0) -> bool:
    """Set parameters of another node through its rcl_interfaces/SetParameters service."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = probe.node.create_client(SetParameters, f"/{node_name}/set_parameters")
    if not client.wait_for_service(timeout_sec=timeout_s):
        return False
    request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
    future = client.call_async(request)
    probe.spin_until(future.done, timeout_s)
    return future.done() and all(r.successful for r in future.result().results)


def call_trigger(probe: Probe, service: str, timeout_s: float = 20.0) -> Any:
    """Call a std_srvs/Trigger service; returns the response (None on timeout)."""
    from std_srvs.srv import Trigger

    client = probe.node.create_client(Trigger, service)
    if not client.wait_for_service(timeout_sec=timeout_s):
        return None
    future = client.call_async(Trigger.Request())
    probe.spin_until(future.done, timeout_s)
    return future.result() if future.done() else None
