"""One writer per output folder: a lock file holding the owner's pid, host and start time.

The lock is created atomically with its content (a fully written temp file hard-linked to the lock
name: the link fails when the name exists, the same guarantee as ``O_CREAT | O_EXCL`` without a
window in which the file exists but is empty). A lock whose process is gone (same host, the pid no
longer runs or now belongs to a process started at another time) is stale and taken over with a
warning; a live one refuses the second writer with :class:`FolderLocked` naming the owner.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import socket
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

LOCK_NAME = ".vtdp.lock"


class FolderLocked(FileExistsError):
    """Another live process writes into this folder (a FileExistsError: the CLI answers exit 2)."""


def _process_start_ticks(pid: int) -> int | None:
    """Start time of ``pid`` in clock ticks since boot (/proc/<pid>/stat field 22); None if unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # the command name (field 2) may hold spaces and parentheses: split after its closing ')'
    fields = stat[stat.rfind(")") + 2:].split()
    try:
        return int(fields[19])
    except (IndexError, ValueError):
        return None


def _pid_running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by someone else
    return True


def owner_alive(owner: dict[str, Any]) -> bool | None:
    """True/False for a lock of this host; None when it belongs to another host (cannot be checked)."""
    if owner.get("host") != socket.gethostname():
        return None
    pid = owner.get("pid")
    if not isinstance(pid, int) or pid <= 0 or not _pid_running(pid):
        return False
    ticks = owner.get("start_ticks")
    current = _process_start_ticks(pid)
    return not (isinstance(ticks, int) and current is not None and current != ticks)  # pid reused: stale


def describe(owner: dict[str, Any]) -> str:
    return f"pid {owner.get('pid')} on {owner.get('host')}, started {owner.get('started')}"


class FolderLock:
    """``<folder>/.vtdp.lock`` held while a run writes into ``folder``; :meth:`release` (or ``with``) ends it."""

    def __init__(self, folder: str | Path, what: str = "run", warn: Any = None) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.what = what
        self._warn = warn or (lambda message: print(message, file=sys.stderr, flush=True))
        self.held = False
        self.took_over: dict[str, Any] | None = None

    def _content(self) -> dict[str, Any]:
        return {"pid": os.getpid(), "host": socket.gethostname(), "what": self.what,
                "started": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                "start_ticks": _process_start_ticks(os.getpid())}

    def _read(self) -> dict[str, Any] | None:
        try:
            data = json.loads(self.path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            return {}  # unreadable: treated as stale below (the lock is only ever written whole)
        return data if isinstance(data, dict) else {}

    def acquire(self) -> FolderLock:
        self.folder.mkdir(parents=True, exist_ok=True)
        content = json.dumps(self._content())
        tmp = self.folder / f"{LOCK_NAME}.{os.getpid()}.tmp"
        with open(tmp, "w") as handle:
            handle.write(content)
            handle.flush()
            os.fsync(handle.fileno())
        try:
            for _ in range(5):
                try:
                    os.link(tmp, self.path)
                except FileExistsError:
                    pass
                else:
                    self.held = True
                    return self
                owner = self._read()
                if owner is None:
                    continue  # released meanwhile: try again
                alive = owner_alive(owner)
                if alive is None:
                    raise FolderLocked(f"{self.folder} is locked by a {owner.get('what', 'run')} on another host "
                                       f"({describe(owner)}); remove {self.path} if that run is gone")
                if alive:
                    raise FolderLocked(f"another {owner.get('what', 'run')} is writing into {self.folder} "
                                       f"({describe(owner)}); wait for it to end or choose another folder")
                # stale: move it aside (only one contender's rename succeeds), then try the link again
                stale = self.folder / f"{LOCK_NAME}.stale.{os.getpid()}"
                try:
                    os.replace(self.path, stale)
                except FileNotFoundError:
                    continue
                stale.unlink(missing_ok=True)
                self.took_over = owner
                who = describe(owner) if owner else "unreadable"
                self._warn(f"warning: taking over the stale lock {self.path} ({who}: that process is gone)")
            raise FolderLocked(f"could not lock {self.folder}: {self.path} keeps changing")
        finally:
            tmp.unlink(missing_ok=True)

    def release(self) -> None:
        """Remove the lock if it is still ours."""
        if not self.held:
            return
        self.held = False
        owner = self._read()
        if owner and owner.get("pid") == os.getpid() and owner.get("host") == socket.gethostname():
            self.path.unlink(missing_ok=True)

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *_exc: object) -> None:
        self.release()


@contextlib.contextmanager
def folder_lock(folder: str | Path, what: str = "run") -> Iterator[FolderLock]:
    lock = FolderLock(folder, what).acquire()
    try:
        yield lock
    finally:
        lock.release()
