"""recorder_node: one rosbag2 (MCAP) per episode, written with rosbags.

Episode events (/vtdp/episode_events): ``start`` opens ``<out_dir>/.partial/<episode_id>``;
``end`` keeps recording until the episode's messages have drained (no message published before the
end event for ``end_grace_s``; at most ``max_drain_s``), then closes and renames the bag to
``<out_dir>/<episode_id>`` atomically; ``abort`` (or a new ``start`` before the end) closes it into
``<out_dir>/rejected/<episode_id>``, and so does a shutdown (SIGTERM/SIGINT) mid-episode; a shutdown
while an ended episode drains finishes it normally. At startup, leftovers of a recorder that died
(``.partial/``) are repaired into ``rejected/`` or removed (vtdp_ros.graph.bagging.recover_partials),
under the folder's lock (``.vtdp.lock``; when another live process holds it, recovery is skipped). An episode
holds the messages published between its start and end events (publisher source timestamps, see
EpisodeWindow). The recorder acknowledges with ``recorder_opened`` / ``recorder_closed`` events
(closed carries the path and per-topic counts). Messages are recorded raw (CDR bytes, not
decoded); the log time is the message's header stamp (sim time in lockstep), else the node clock.
On the sensor and state topics a message is written once the next one of its topic arrives: a later message
with the same (non-zero) header stamp replaces it (a sensor publishes one message per stamp; in the lockstep
graph an earlier reset of the same scene gives the same stamps, and its message can still be in flight when
the episode starts); ``recorder_closed`` counts those replaced under ``dropped.replaced_same_stamp``. Commands
are written as they come (a commander may leave the stamps at zero). Latched state that reaches the recorder
only after an episode's start (published before it, so outside the window) is written into the episode once.
"""

from __future__ import annotations

import time
from functools import partial
from pathlib import Path

from rclpy.node import Node

from msgs_py import semantic
from msgs_py import topics as T
from msgs_py.errors import MessageFormatError
from msgs_py.stamps import header_from_cdr
from vtdp_ros.datagen.lock import FolderLock, FolderLocked
from vtdp_ros.graph.bagging import EpisodeBag, EpisodeWindow, recover_partials
from vtdp_ros.nodes.common import declare, now_ns, publisher, steady_timer, subscription

DEFAULT_TOPICS = ["group:sim_robot", "group:sim_tactile", "group:sim_camera", "group:merger", "group:commands"]
REJECTED_DIR = "rejected"  # aborted / interrupted episodes (closed, readable)


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__("recorder")
        p = declare(
            self,
            {
                "out_dir": "episodes",
                "topics": DEFAULT_TOPICS,
                "end_grace_s": 0.5,
                "preroll_s": 1.0,
                "max_drain_s": 30.0,
            },
        )
        self.out_dir = Path(p["out_dir"]).resolve()
        self.end_grace_s = float(p["end_grace_s"])
        self.specs = [s for s in T.resolve_topics(list(p["topics"])) if s.name != T.EPISODE_EVENTS.name]
        self.bag: EpisodeBag | None = None
        self.window = EpisodeWindow(float(p["preroll_s"]))
        self.max_drain_s = float(p["max_drain_s"])
        self._end_seen_s = self._last_relevant_s = 0.0
        self._headerless = {
            s.name for s in self.specs if s.msg_type in ("std_msgs/msg/String", "rosgraph_msgs/msg/Clock")
        }
        self._pending: tuple[str, semantic.EpisodeEvent] | None = None
        self._close_timer = None
        self._latched_names = {s.name for s in self.specs if s.qos == "latched"}
        self._latched: dict[str, bytes] = {}
        self._one_per_stamp = {s.name for s in self.specs if s.qos in ("sensor", "state")}
        self._held: dict[str, tuple[int, bytes]] = {}      # per sensor/state topic: the newest message, not written
        self._replaced: dict[str, int] = {}
        self._latched_in_bag: set[str] = set()             # latched topics already written into the open bag
        self._events_pub = publisher(self, T.EPISODE_EVENTS)
        subscription(self, T.EPISODE_EVENTS, self._on_event)
        for spec in self.specs:
            qos = spec.qos if spec.qos == "latched" else "record"
            subscription(self, spec, partial(self._on_raw, spec.name), qos=qos, raw=True)
        self._lock: FolderLock | None = FolderLock(self.out_dir, "recorder_node", warn=self.get_logger().warning)
        try:
            self._lock.acquire()
        except FolderLocked as error:
            self._lock = None
            self.get_logger().warning(f"not recovering leftovers: {error}")
        else:
            for found in recover_partials(self.out_dir, self.out_dir / REJECTED_DIR):
                self.get_logger().warning(f"leftover .partial/{found.episode_id} of a recorder that died: "
                                          f"{found.action} ({found.detail})")
        self.get_logger().info(f"recording {len(self.specs)} topics per episode into {self.out_dir}")

    def _on_raw(self, topic: str, data: bytes, info: dict) -> None:
        if topic in self._latched_names:
            self._latched[topic] = data  # re-written at the start of every episode
            if self.bag is not None and topic not in self._headerless and topic not in self._latched_in_bag:
                # latched state that reached this recorder only after the episode's start (published long before
                # it, so outside the window) still holds for the episode: written once (a loaded CI run lost it)
                self._write(topic, header_from_cdr(data)[0], data)
                self._latched_in_bag.add(topic)
                return
        log_ns = now_ns(self) if topic in self._headerless else header_from_cdr(data)[0]
        sequence = info.get("publication_sequence_number")
        if self.window.offer(topic, int(info["source_timestamp"]), log_ns, data, sequence) and self.bag is not None:
            self._write(topic, log_ns, data)
        if self.window.end_ns is None or int(info["source_timestamp"]) <= self.window.end_ns:
            self._last_relevant_s = time.monotonic()  # still working through messages up to the end

    def _on_event(self, msg, info: dict) -> None:  # noqa: ANN001
        try:
            event = semantic.decode(msg, expected=semantic.EpisodeEvent)
        except MessageFormatError as error:
            self.get_logger().warning(f"rejected episode event: {error}")
            return
        if event.event == "start":
            self._finalize_now()  # an unfinished previous episode is abandoned
            self._open(event, int(info["source_timestamp"]))
        elif (
            event.event in ("end", "abort")
            and self.bag is not None
            and event.episode_id == self.bag.episode_id
            and self._close_timer is None
        ):
            self._pending = (event.event, event)
            self.window.end(int(info["source_timestamp"]))
            self._end_seen_s = time.monotonic()
            self._close_timer = steady_timer(self, 0.05, self._maybe_finalize)

    def _maybe_finalize(self) -> None:
        """Close once the episode has drained: for ``end_grace_s`` no message published before the end
        event was processed (a lagging recorder still works through its queues) and no sequence gaps
        (samples the middleware is still repairing); or after ``max_drain_s``."""
        now = time.monotonic()
        quiet = now - max(self._end_seen_s, self._last_relevant_s) >= self.end_grace_s
        if (quiet and not self.window.missing()) or now - self._end_seen_s > self.max_drain_s:
            self._finalize_now()

    def _open(self, event: semantic.EpisodeEvent, start_ns: int) -> None:
        try:
            self.bag = EpisodeBag(self.out_dir, event.episode_id, {s.name: s.msg_type for s in self.specs})
        except (ValueError, FileExistsError) as error:
            self.get_logger().error(f"cannot record episode {event.episode_id!r}: {error}")
            return
        for topic, data in self._latched.items():
            # latched state (the camera extrinsic) is re-written; a latched semantic String (the skill plan) is not:
            # it may be an earlier episode's, and it has no header to parse (the episode's executor publishes the
            # plan it runs after the start event)
            if topic not in self._headerless:
                self._write(topic, header_from_cdr(data)[0], data)
        self._latched_in_bag = {t for t in self._latched if t not in self._headerless}
        for topic, log_ns, data in self.window.start(start_ns):
            self._write(topic, log_ns, data)
        info = {"path": str(self.bag.partial_path)}
        self._announce("recorder_opened", event, info)

    def _write(self, topic: str, log_ns: int, data: bytes) -> None:
        """Into the open bag; a sensor/state message waits for the next of its topic (same stamp: replaced)."""
        assert self.bag is not None
        if topic not in self._one_per_stamp or log_ns == 0:
            self.bag.write(topic, log_ns, data)
            return
        held = self._held.get(topic)
        if held is not None:
            if held[0] == log_ns:
                self._replaced[topic] = self._replaced.get(topic, 0) + 1
            else:
                self.bag.write(topic, *held)
        self._held[topic] = (log_ns, data)

    def _flush_held(self) -> dict[str, int]:
        assert self.bag is not None
        for topic, (log_ns, data) in self._held.items():
            self.bag.write(topic, log_ns, data)
        replaced = dict(self._replaced)
        self._held.clear()
        self._replaced.clear()
        return replaced

    def _finalize_now(self) -> None:
        if self._close_timer is not None:
            self.destroy_timer(self._close_timer)
            self._close_timer = None
        if self.bag is None:
            return
        replaced = self._flush_held()
        bag, self.bag = self.bag, None
        dropped = {
            "before_start": dict(self.window.dropped_before),
            "after_end": dict(self.window.dropped_after),
            "never_delivered": self.window.missing(),
            "replaced_same_stamp": replaced,
        }
        self.window.close()
        kind, event = self._pending or ("abort", semantic.EpisodeEvent("abort", bag.episode_id))
        self._pending = None
        path = bag.finish() if kind == "end" else bag.finish(self.out_dir / REJECTED_DIR / bag.episode_id)
        self._announce(
            "recorder_closed",
            event,
            {"path": str(path), "finished": kind == "end", "counts": dict(bag.counts), "dropped": dropped},
        )

    def _announce(self, kind: str, event: semantic.EpisodeEvent, info: dict) -> None:
        ack = semantic.EpisodeEvent(kind, event.episode_id, task=event.task, seed=event.seed, info=info)  # type: ignore[arg-type]
        self._events_pub.publish(semantic.encode(ack))
        self.get_logger().info(f"{kind} {event.episode_id}: {info.get('path')}")

    def close(self) -> None:
        """On shutdown (no publishing: the context may be gone) an open episode is closed into rejected/,
        one that has ended and is still draining is finished; then the folder lock is released."""
        if self.bag is not None:
            self._flush_held()
            bag, self.bag = self.bag, None
            ended = self._pending is not None and self._pending[0] == "end"
            path = bag.finish() if ended else bag.finish(self.out_dir / REJECTED_DIR / bag.episode_id)
            self.get_logger().info(f"shutdown: episode {bag.episode_id} closed into {path}")
        if self._lock is not None:
            self._lock.release()
            self._lock = None


def main(argv: list[str] | None = None) -> int:
    from vtdp_ros.nodes.common import run_main

    return run_main(lambda: [RecorderNode()], argv)


if __name__ == "__main__":
    raise SystemExit(main())
