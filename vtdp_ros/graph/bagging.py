"""One rosbag2 (MCAP) per episode, written with rosbags; crash-safe finalization.

A bag is written to ``<out_dir>/.partial/<episode_id>/`` and, once closed, renamed to
``<out_dir>/<episode_id>/`` (a same-filesystem directory rename, atomic). A crash while recording
leaves only a ``.partial`` directory behind; a finished episode is never touched again.
:func:`recover_partials` (run by the next writer into that folder, under its lock) repairs such a
leftover: a closed bag is moved as it is, a torn one (no summary, no metadata.yaml: its writer was
killed) is re-written from its complete MCAP chunks, one with nothing readable is deleted.
"""

from __future__ import annotations

import dataclasses
import re
import shutil
import struct
from collections import Counter, deque
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, nullcontext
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

    def __init__(self, out_dir: str | Path, episode_id: str, topics: dict[str, str],
                 guard: Callable[[], AbstractContextManager[object]] = nullcontext) -> None:
        """``guard``: a context manager around every write and the finish (datagen: signals wait for it)."""
        if not _SAFE_ID.match(episode_id) or episode_id.startswith("."):
            raise ValueError(f"episode_id must match {_SAFE_ID.pattern} and not start with '.', got {episode_id!r}")
        self.out_dir = Path(out_dir)
        self.episode_id = episode_id
        self.final_path = self.out_dir / episode_id
        if self.final_path.exists():
            raise FileExistsError(f"episode bag exists already: {self.final_path}")
        self.partial_path = self.out_dir / ".partial" / episode_id
        if self.partial_path.exists():  # rosbags' Writer would fail with WriterError
            raise FileExistsError(f"a stale partial bag is in the way: {self.partial_path} (left by a process that "
                                  "died while recording; recover_partials() repairs or removes it)")
        self.partial_path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = Writer(self.partial_path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        store = typestore()
        self._connections = {
            topic: self._writer.add_connection(topic, msg_type, typestore=store) for topic, msg_type in topics.items()
        }
        self.counts: Counter[str] = Counter()
        self.closed = False
        self._guard = guard

    def write(self, topic: str, timestamp_ns: int, cdr: bytes) -> None:
        """Append one serialized (CDR, with encapsulation header) message."""
        if self.closed:
            raise RuntimeError(f"episode {self.episode_id} is closed")
        with self._guard():
            self._writer.write(self._connections[topic], int(timestamp_ns), cdr)
            self.counts[topic] += 1

    def finish(self, final_path: str | Path | None = None) -> Path:
        """Close the bag and move it to its final name (default ``<out_dir>/<episode_id>``; e.g.
        ``<out_dir>/rejected/<episode_id>`` for an interrupted one); returns that path."""
        target = Path(final_path) if final_path is not None else self.final_path
        if final_path is not None:  # e.g. rejected/<id> of an earlier try of this episode: never merge into it
            stem, n = target.name, 2
            while target.exists():
                target, n = target.with_name(f"{stem}-{n}"), n + 1
        with self._guard():
            if not self.closed:
                self._writer.close()
                self.closed = True
            target.parent.mkdir(parents=True, exist_ok=True)
            self.partial_path.rename(target)
        try:
            self.partial_path.parent.rmdir()  # .partial/ itself, once no bag is open in it
        except OSError:
            pass
        return target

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


_MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclasses.dataclass
class RecoveredBag:
    """What :func:`recover_partials` did with one leftover ``.partial/<episode_id>``."""

    episode_id: str
    path: Path | None          # the readable bag now (None: deleted)
    action: str                # "moved" (it was closed), "repaired" (re-written from its chunks), "deleted"
    messages: int              # messages in the readable bag (0 when deleted)
    detail: str = ""
    counts: dict[str, int] = dataclasses.field(default_factory=dict)  # per topic, of the readable bag


def _records(data: bytes, start: int, end: int) -> Iterator[tuple[int, bytes]]:
    """(opcode, body) of every complete MCAP record in ``data[start:end]``; stops at a torn one."""
    pos = start
    while pos + 9 <= end:
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if pos + 9 + length > end:
            return
        yield opcode, data[pos + 9:pos + 9 + length]
        pos += 9 + length


def _string(body: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", body, pos)
    return body[pos + 4:pos + 4 + n].decode(), pos + 4 + n


def salvage_mcap(path: Path) -> tuple[dict[int, tuple[str, str]], list[tuple[int, int, bytes]]]:
    """Channels {id: (topic, msgtype)} and messages [(channel_id, log_time_ns, cdr)] of every complete record
    of a possibly torn MCAP file (a writer killed before writing its summary)."""
    from rosbags.rosbag2.storage_mcap import decompress

    data = path.read_bytes()
    if len(data) < len(_MCAP_MAGIC):
        raise ValueError(f"{path.name}: {len(data)} bytes (nothing reached the disk)")
    if not data.startswith(_MCAP_MAGIC):
        raise ValueError(f"{path}: not an MCAP file")
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    messages: list[tuple[int, int, bytes]] = []

    def visit(blob: bytes, start: int, end: int, nested: bool) -> None:
        for opcode, body in _records(blob, start, end):
            if opcode == 0x03:  # schema: id, name (the ROS type), encoding, data
                (sid,) = struct.unpack_from("<H", body, 0)
                schemas[sid], _ = _string(body, 2)
            elif opcode == 0x04:  # channel: id, schema id, topic, message encoding, metadata
                cid, sid = struct.unpack_from("<HH", body, 0)
                topic, _ = _string(body, 4)
                if sid in schemas:
                    channels[cid] = (topic, schemas[sid])
            elif opcode == 0x05:  # message: channel id, sequence, log time, publish time, data
                cid, _, log_ns, _ = struct.unpack_from("<HIQQ", body, 0)
                messages.append((cid, log_ns, bytes(body[22:])))
            elif opcode == 0x06 and not nested:  # chunk: start, end, size, crc, compression, records
                _, _, size, crc = struct.unpack_from("<QQQI", body, 0)
                compression, pos = _string(body, 28)
                (compressed_size,) = struct.unpack_from("<Q", body, pos)
                raw = decompress(body[pos + 8:pos + 8 + compressed_size], compression, size, crc)
                visit(raw, 0, len(raw), True)
            elif opcode == 0x02:  # footer: the file was complete
                return

    visit(data, len(_MCAP_MAGIC), len(data), False)
    return channels, [m for m in messages if m[0] in channels]


def _readable_counts(bag: Path) -> dict[str, int]:
    """Messages per topic of a closed bag (AnyReader reads it through); raises when it cannot be read."""
    from rosbags.highlevel import AnyReader

    counts: Counter[str] = Counter()
    with AnyReader([bag]) as reader:
        for connection, _, _ in reader.messages():
            counts[connection.topic] += 1
    return dict(counts)


def recover_partials(out_dir: str | Path, into_dir: str | Path) -> list[RecoveredBag]:
    """Make every leftover under ``<out_dir>/.partial/`` readable or remove it (call only while no other
    process writes into ``out_dir``, i.e. under its lock). A readable bag ends up at
    ``<into_dir>/<episode_id>``; ``.partial/`` itself is removed when empty."""
    partial_root = Path(out_dir) / ".partial"
    into_dir = Path(into_dir)
    results: list[RecoveredBag] = []
    if not partial_root.is_dir():
        return results
    for leftover in sorted(partial_root.iterdir()):
        eid = leftover.name
        target = into_dir / eid
        if leftover.name.startswith(".") or not leftover.is_dir():  # e.g. .recovering/ of a repair that died
            _remove(leftover)
            continue
        if target.exists() or (Path(out_dir) / eid).exists():
            _remove(leftover)
            results.append(RecoveredBag(eid, None, "deleted", 0, "a finished bag of this episode exists"))
            continue
        try:
            counts = _readable_counts(leftover)  # closed (metadata.yaml + summary): move it as it is
        except Exception:  # noqa: BLE001 - torn: repaired below
            counts = None
        if counts is not None:
            target.parent.mkdir(parents=True, exist_ok=True)
            leftover.rename(target)
            results.append(RecoveredBag(eid, target, "moved", sum(counts.values()), "a closed bag", counts))
            continue
        results.append(_repair(leftover, target))
    if partial_root.is_dir() and not any(partial_root.iterdir()):
        partial_root.rmdir()
    return results


def _repair(leftover: Path, target: Path) -> RecoveredBag:
    eid = leftover.name
    files = sorted(leftover.glob("*.mcap"))
    try:
        if not files:
            raise ValueError("no .mcap file")
        channels, messages = salvage_mcap(files[0])
    except Exception as error:  # noqa: BLE001 - garbage: nothing to keep
        _remove(leftover)
        return RecoveredBag(eid, None, "deleted", 0, f"unreadable: {error}")
    if not messages:
        _remove(leftover)
        return RecoveredBag(eid, None, "deleted", 0, "no complete message on disk")
    store = typestore()
    scratch = leftover.parent / ".recovering" / eid  # the .mcap inside is named after its folder
    _remove(scratch)
    scratch.parent.mkdir(exist_ok=True)
    writer = Writer(scratch, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    connections, skipped = {}, 0
    for cid, (topic, msgtype) in channels.items():
        try:
            connections[cid] = writer.add_connection(topic, msgtype, typestore=store)
        except Exception:  # noqa: BLE001 - a type this typestore lacks: its messages are dropped
            continue
    kept = 0
    for cid, log_ns, cdr in sorted(messages, key=lambda m: m[1]):
        if cid in connections:
            writer.write(connections[cid], log_ns, cdr)
            kept += 1
        else:
            skipped += 1
    writer.close()
    target.parent.mkdir(parents=True, exist_ok=True)
    scratch.rename(target)
    scratch.parent.rmdir()
    _remove(leftover)
    detail = f"re-written from its complete chunks ({kept} messages" + (f", {skipped} of unknown types dropped)"
                                                                       if skipped else ")")
    return RecoveredBag(eid, target, "repaired", kept, detail, _readable_counts(target))


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists() or path.is_symlink():
        path.unlink(missing_ok=True)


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
