"""A node process dies with its launcher, even when the launcher is killed with SIGKILL (stdlib only).

The Supervisor puts the launcher's pid in ``VTDP_LAUNCHER_PID``. The node process itself (imported
first thing by ``vtdp_ros.nodes``, before rclpy) then

- asks the kernel for SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)``; set in the node
  process, since it fires on the death of the parent *thread* that forked it);
- checks ``getppid()`` against that pid, for a launcher that died before the prctl took effect;
- runs a watchdog thread doing the same check every ``poll_s`` (also where prctl is unavailable):
  on a change it sends SIGTERM to itself (rclpy shuts the node down cleanly) and, if the process
  is still alive ``grace_s`` later, ends it with ``os._exit``.

Without the variable (a node started by hand) nothing is armed.

:func:`quiet_startup_signals`: until rclpy installs its own handlers (``run_main``), SIGINT/SIGTERM
end a node process with exit 0 instead of a KeyboardInterrupt traceback from a half-done import.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

LAUNCHER_PID_ENV = "VTDP_LAUNCHER_PID"
PR_SET_PDEATHSIG = 1
_ARMED = {"done": False}


def _set_pdeathsig(signum: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signum), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _parent_gone(expected_pid: int, grace_s: float) -> None:
    print(f"[{os.getpid()}] launcher {expected_pid} is gone: shutting down", file=sys.stderr, flush=True)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(grace_s)
    os._exit(128 + signal.SIGTERM)  # the clean shutdown did not finish in time


def die_with_launcher(poll_s: float = 0.5, grace_s: float = 3.0) -> bool:
    """Arm the parent-death handling when started by a launcher; True when armed. Idempotent.

    The variable is removed from the environment, so processes this node starts are not affected."""
    if _ARMED["done"]:
        return True
    value = os.environ.pop(LAUNCHER_PID_ENV, None)
    if not value:
        return False
    try:
        expected = int(value)
    except ValueError:
        return False
    _ARMED["done"] = True
    _set_pdeathsig(signal.SIGTERM)

    def watch() -> None:
        while os.getppid() == expected:
            time.sleep(poll_s)
        _parent_gone(expected, grace_s)

    # daemon: never keeps the process alive; checks getppid() first, so a launcher that died before the
    # prctl above is noticed at once
    threading.Thread(target=watch, name="launcher-watchdog", daemon=True).start()
    return True


def is_node_process() -> bool:
    """True in a ``python -m vtdp_ros.nodes.<node>`` process (not in a test or tool importing the package)."""
    argv = list(getattr(sys, "orig_argv", []))
    return any(a == "-m" and b.startswith("vtdp_ros.nodes.") for a, b in zip(argv, argv[1:], strict=False))


def _exit_quietly(signum: int, _frame: object) -> None:
    raise SystemExit(0)  # nothing is running yet: leaving is the clean shutdown


def quiet_startup_signals() -> None:
    """In a node process: SIGINT/SIGTERM before rclpy is up exit 0 (main thread only)."""
    if is_node_process() and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _exit_quietly)
        signal.signal(signal.SIGTERM, _exit_quietly)


def default_signals() -> None:
    """Back to Python's defaults, right before rclpy.init installs its own SIGINT/SIGTERM handling."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
