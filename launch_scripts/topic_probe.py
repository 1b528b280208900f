"""A small rclpy node that checks that contract topics are alive (publisher present, message seen)."""

from __future__ import annotations

from vtdp_ros.graph.ros_env import configure_ros_env

configure_ros_env()

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from msgs_py.topics import TopicSpec, qos_profile  # noqa: E402


class TopicProbe:
    """Subscribes (best-effort compatible QoS of the contract) to every spec and records arrivals."""

    def __init__(self, specs: list[TopicSpec], require_messages: bool = True) -> None:
        self.specs = list(dict.fromkeys(specs))
        self.require_messages = require_messages
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("graph_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.seen: dict[str, int] = {s.name: 0 for s in self.specs}
        self.subscriptions = {spec.name: self._subscribe(spec, qos_profile(spec.qos)) for spec in self.specs}
        self.best_effort: set[str] = set()

    def _subscribe(self, spec: TopicSpec, qos: object):  # noqa: ANN202 - rclpy Subscription
        return self.node.create_subscription(spec.msg_class, spec.name, lambda _m, n=spec.name: self._seen(n), qos,
                                             raw=True)

    def _seen(self, name: str) -> None:
        self.seen[name] += 1

    def _match_best_effort_publishers(self) -> None:
        """A reliable probe hears nothing from a best-effort publisher (realsense-ros with SENSOR_DATA QoS):
        once only best-effort publishers are seen on a silent topic, probe it best-effort too (reliable
        publishers keep the contract's QoS, so the sim graph's probes are unchanged)."""
        from rclpy.qos import ReliabilityPolicy

        for spec in self.specs:
            if self.seen[spec.name] or spec.name in self.best_effort:
                continue
            infos = self.node.get_publishers_info_by_topic(spec.name)
            if infos and all(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
                qos = qos_profile(spec.qos)
                qos.reliability = ReliabilityPolicy.BEST_EFFORT
                self.node.destroy_subscription(self.subscriptions[spec.name])
                self.subscriptions[spec.name] = self._subscribe(spec, qos)
                self.best_effort.add(spec.name)

    def spin_once(self, timeout_s: float) -> None:
        self._match_best_effort_publishers()
        self.executor.spin_once(timeout_sec=timeout_s)

    def alive(self, spec: TopicSpec) -> bool:
        if self.node.count_publishers(spec.name) == 0:
            return False
        return self.seen[spec.name] > 0 or not self.require_messages

    def missing(self) -> list[TopicSpec]:
        return [s for s in self.specs if not self.alive(s)]

    def all_alive(self) -> bool:
        return not self.missing()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
