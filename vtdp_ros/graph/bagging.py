"""One rosbag2 (MCAP) per episode, written with rosbags; crash-safe finalization.

A bag is written to ``<out_dir>/.partial/<episode_id>/`` and, once closed, renamed to
``<out_dir>/<episode_id>/`` (a same-filesystem directory rename, atomic). A crash while recording
leaves only a ``.partial`` directory behind; a finished episode is never touched again.
"""

from __future__ import annotations

import re
from collections import Counter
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
