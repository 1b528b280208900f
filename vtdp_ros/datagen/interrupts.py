"""SIGINT / SIGTERM for datagen: stop promptly without ever leaving a half-written bag or manifest.

While no file is being written, a signal raises :class:`Interrupted` at once (planning, scene reset,
loading skills). Inside :func:`deferred` (an episode's bag is being created or finished, the manifest
is being replaced) it is only noted and raised when the outermost block ends, or earlier by
:func:`check` at a safe point. While an episode executes, :func:`responsive` switches back to raising
at once, except inside a bag write (the bag's guard is :func:`deferred` again), so the bag always
holds whole messages. Either way the episode's bag is closed into rejected/ with a manifest entry
before the process exits.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

HANDLED = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """A SIGINT or SIGTERM stopped the run (a KeyboardInterrupt, so ``except Exception`` lets it through)."""

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        self.signal_name = signal.Signals(self.signum).name
        super().__init__(f"interrupted by {self.signal_name}")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum  # the shell's convention for a death by that signal


class _State:
    def __init__(self) -> None:
        self.pending: int | None = None   # signal received, not yet raised
        self.raised = False               # Interrupted has been raised: later signals only finish the work
        self.depth = 0                    # nesting of deferred()
        self.installed = False


_STATE = _State()


def _handler(signum: int, _frame: Any) -> None:
    if _STATE.raised or _STATE.pending is not None:
        print(f"datagen: {signal.Signals(signum).name} again: still closing the interrupted episode's bag",
              file=sys.stderr, flush=True)
        return
    _STATE.pending = signum
    if _STATE.depth == 0:
        _raise()


def _raise() -> None:
    signum, _STATE.pending = _STATE.pending, None
    if signum is None:
        return
    _STATE.raised = True
    raise Interrupted(signum)


def check() -> None:
    """Raise :class:`Interrupted` if a signal arrived (call where files are consistent)."""
    if _STATE.pending is not None:
        _raise()


def pending() -> bool:
    return _STATE.pending is not None


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Signals received inside are raised by :func:`check` or at the end of the outermost block."""
    _STATE.depth += 1
    try:
        yield
    finally:
        _STATE.depth -= 1
    if _STATE.depth == 0:
        check()


@contextlib.contextmanager
def responsive() -> Iterator[None]:
    """Inside a deferred block: raise at once again (a pending signal on entry), except in nested deferred()."""
    saved, _STATE.depth = _STATE.depth, 0
    try:
        check()
        yield
    finally:
        _STATE.depth = saved


@contextlib.contextmanager
def handling_signals() -> Iterator[None]:
    """Install the SIGINT/SIGTERM handlers for the block (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread() or _STATE.installed:
        yield
        return
    previous = {sig: signal.signal(sig, _handler) for sig in HANDLED}
    _STATE.installed, _STATE.pending, _STATE.raised, _STATE.depth = True, None, False, 0
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        _STATE.installed, _STATE.pending, _STATE.raised = False, None, False
