"""One rosbag2 (MCAP) per episode, written with rosbags; crash-safe finalization.

A bag is written to ``<out_dir>/.partial/<episode_id>/`` and, once closed, renamed to
``<out_dir>/<episode_id>/`` (a same-filesystem directory rename, atomic). A crash while recording
leaves only a ``.partial`` directory behind; a finished episode is never touched again.
"""

from __future__ import annotations

import re
from collections import Counter, deque
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

_TYPESTORE = None
_SAFE_ID = re.compile(r"^[A-Za-z0-9_.-]+$")


def typestore():  # noqa: ANN201 - rosbags Typestore
    """The ROS 2 Jazzy typestore (message definitions for bag connections)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


class EpisodeBag:
    """An open episode bag: :meth:`write` CDR bytes per topic, then :meth:`finish` or :meth:`abandon`."""

    def __init__(self, out_dir: str | Path, episode_id: str, topics: dict[str, str]) -> None:
        if not _SAFE_ID.match(episode_id) or episode_id.startswith("."):
            raise ValueError(f"episode_id must match {_SAFE_ID.pattern} and not start with '.', got {episode_id!r}")
        self.out_dir = Path(out_dir)
        self.episode_id = episode_id
        self.final_path = self.out_dir / episode_id
        if self.final_path.exists():
            raise FileExistsError(f"episode bag exists already: {self.final_path}")
        self.partial_path = self.out_dir / ".partial" / episode_id
        self.partial_path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = Writer(self.partial_path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        store = typestore()
        self._connections = {
            topic: self._writer.add_connection(topic, msg_type, typestore=store) for topic, msg_type in topics.items()
        }
        self.counts: Counter[str] = Counter()
        self.closed = False

    def write(self, topic: str, timestamp_ns: int, cdr: bytes) -> None:
        """Append one serialized (CDR, with encapsulation header) message."""
        if self.closed:
            raise RuntimeError(f"episode {self.episode_id} is closed")
        self._writer.write(self._connections[topic], int(timestamp_ns), cdr)
        self.counts[topic] += 1

    def finish(self) -> Path:
        """Close the bag and move it to its final name; returns that path."""
        self._writer.close()
        self.closed = True
        self.partial_path.rename(self.final_path)
        return self.final_path

    def abandon(self) -> Path:
        """Close without publishing the bag (it stays under .partial/); returns its path."""
        if not self.closed:
            self._writer.close()
            self.closed = True
        return self.partial_path


def read_counts(bag_path: str | Path) -> dict[str, int]:
    """Message count per topic of a finished bag, read back with rosbags."""
    from rosbags.rosbag2 import Reader

    counts: Counter[str] = Counter()
    with Reader(bag_path) as reader:
        for connection, _, _ in reader.messages():
            counts[connection.topic] += 1
    return dict(counts)


class EpisodeWindow:
    """Which messages belong to an episode: those *published* between the start and end events.

    Membership goes by the publisher's source timestamp (same host clock as the events' source
    timestamps), not by when the recorder gets round to a message, so a recorder that lags behind
    neither leaks the previous episode's tail into a bag nor loses the first messages of one that
    were delivered ahead of the start event: a pre-roll buffer of ``preroll_s`` keeps recent
    messages until it is known whether they belong to the next episode.
    """

    def __init__(self, preroll_s: float) -> None:
        self.preroll_ns = int(preroll_s * 1e9)
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self._buffer: deque[tuple[int, str, int, bytes, int | None]] = deque()
        self._sequences: dict[str, list[int]] = {}  # per topic: publication sequence numbers in the window
        self._last_before: dict[str, int] = {}  # per topic: newest sequence number published before it
        self.dropped_before: Counter[str] = Counter()  # open window, published before its start
        self.dropped_after: Counter[str] = Counter()  # published after its end

    @property
    def open(self) -> bool:
        return self.start_ns is not None

    def start(self, start_ns: int) -> list[tuple[str, int, bytes]]:
        """Open a window; returns buffered (topic, log_ns, data) published at or after ``start_ns``."""
        self.start_ns, self.end_ns = start_ns, None
        self._sequences.clear()
        self.dropped_before.clear()
        self.dropped_after.clear()
        early = [item for item in self._buffer if item[0] >= start_ns]
        self._buffer.clear()
        for _, topic, _, _, sequence in early:
            if sequence is not None:
                self._sequences.setdefault(topic, []).append(int(sequence))
        return [(topic, log_ns, data) for _, topic, log_ns, data, _ in early]

    def end(self, end_ns: int) -> None:
        self.end_ns = end_ns

    def missing(self) -> dict[str, int]:
        """Per topic, samples between the first and last received of the window not received yet
        (single publisher per topic assumed; with several, sequence numbers interleave: 0 then)."""
        out = {}
        for topic, seqs in self._sequences.items():
            unique = set(seqs)
            if len(unique) != len(seqs):  # more than one publisher: no gap accounting
                continue
            low = min(unique)
            before = self._last_before.get(topic)
            if before is not None and before < low:
                low = before + 1  # samples right after the start that have not arrived yet
            gap = max(unique) - low + 1 - len(unique)
            if gap:
                out[topic] = gap
        return out

    def close(self) -> None:
        self.start_ns = self.end_ns = None
        self._sequences.clear()
        self.dropped_before.clear()
        self.dropped_after.clear()

    def offer(self, topic: str, source_ns: int, log_ns: int, data: bytes, sequence: int | None = None) -> bool:
        """True when the message belongs to the open episode (write it); otherwise it is buffered.

        ``sequence`` (the publisher's sequence number) lets :meth:`missing` see samples that the
        middleware has yet to deliver (reliable repairs of lost datagrams arrive late)."""
        if (
            self.start_ns is not None
            and source_ns >= self.start_ns
            and (self.end_ns is None or source_ns <= self.end_ns)
        ):
            if sequence is not None:
                self._sequences.setdefault(topic, []).append(int(sequence))
            return True
        if sequence is not None and (self.start_ns is None or source_ns < self.start_ns):
            self._last_before[topic] = max(int(sequence), self._last_before.get(topic, -1))
        if self.start_ns is not None:
            (self.dropped_before if source_ns < self.start_ns else self.dropped_after)[topic] += 1
        else:
            self._buffer.append((source_ns, topic, log_ns, data, sequence))
            while self._buffer and self._buffer[0][0] < source_ns - self.preroll_ns:
                self._buffer.popleft()
        return False
