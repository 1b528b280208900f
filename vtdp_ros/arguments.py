"""Checked argparse types for the `vtdp` commands: counts, seeds, finite numbers, input and output paths.

Each is a ``type=`` callable; argparse turns its ArgumentTypeError into ``vtdp ...: error: argument --out:
<message>`` and exit code 2 before the command starts any work. ``check_output_*`` are also callable from
a command body (raising :class:`sim_bridge.validation.UsageError`) for paths that depend on a config.

Importing this module imports no sim_bridge (whose import loads PyBullet and prints its banner on stderr):
a bad argument gets exactly one line on stderr.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from pathlib import Path

MAX_SEED = 2**32 - 1  # numpy / PyBullet seeds


def positive_int(text: str) -> int:
    """An integer >= 1 (episode counts, steps, frames)."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value


def nonnegative_int(text: str) -> int:
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return value


def seed(text: str) -> int:
    """A scene seed: 0 .. 2**32 - 1 (numpy's range)."""
    value = _int(text)
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"expected a seed in 0..{MAX_SEED}, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 (durations, sizes); nan and inf are refused."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value


def _int(text: str) -> int:
    try:
        return int(text, 10)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


# ---- paths -----------------------------------------------------------------------------------------------
def existing_dir(text: str) -> Path:
    path = Path(text).expanduser()
    _check_name(path)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"no such directory: {path}")
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"not a directory: {path}")
    return path


def existing_file(text: str) -> Path:
    path = Path(text).expanduser()
    _check_name(path)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"no such file: {path}")
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"not a file: {path}")
    return path


def _check_name(path: Path) -> None:
    try:
        path.exists()
    except (OSError, ValueError) as error:
        raise argparse.ArgumentTypeError(_path_error(path, error)) from None


def output_dir(text: str) -> Path:
    """A folder to write into: an existing directory, or a new one whose nearest existing parent is writable."""
    path = Path(text).expanduser()
    problem = output_dir_problem(path)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return path


def output_file(text: str) -> Path:
    """A file to write: not a directory, and its folder (or nearest existing parent) writable."""
    path = Path(text).expanduser()
    problem = output_file_problem(path)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return path


def check_output_dir(path: Path, option: str) -> Path:
    """UsageError naming ``option`` when ``path`` cannot be an output folder (for config-derived defaults)."""
    problem = output_dir_problem(Path(path))
    if problem:
        from sim_bridge.validation import UsageError

        raise UsageError(f"{option}: {problem}")
    return Path(path)


def check_output_file(path: Path, option: str) -> Path:
    problem = output_file_problem(Path(path))
    if problem:
        from sim_bridge.validation import UsageError

        raise UsageError(f"{option}: {problem}")
    return Path(path)


def output_dir_problem(path: Path) -> str | None:
    """Why ``path`` cannot be an output folder, or None."""
    try:
        if path.exists():
            if not path.is_dir():
                return f"{path} exists and is not a directory"
            return _writable_problem(path)
        return _parent_problem(path)
    except (OSError, ValueError) as error:  # a name too long, a NUL byte, a loop of links
        return _path_error(path, error)


def output_file_problem(path: Path) -> str | None:
    """Why ``path`` cannot be an output file, or None."""
    try:
        if path.is_dir():
            return f"{path} is a directory (expected a file name)"
        if path.exists():
            return _writable_problem(path.parent)
        return _parent_problem(path)
    except (OSError, ValueError) as error:
        return _path_error(path, error)


def _path_error(path: Path, error: Exception) -> str:
    reason = error.strerror if isinstance(error, OSError) and error.strerror else str(error)
    shown = str(path) if len(str(path)) <= 80 else str(path)[:77] + "..."
    return f"unusable path {shown!r}: {reason}"


def _parent_problem(path: Path) -> str | None:
    """The nearest existing ancestor must be a writable directory (the rest is created)."""
    parent = path.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        return f"cannot create {path}: {parent} is not a directory"
    return _writable_problem(parent)


def _writable_problem(directory: Path) -> str | None:
    # A real write, not os.access: as root access() says yes on a read-only file system's permissions.
    try:
        with tempfile.TemporaryFile(dir=directory, prefix=".vtdp-write-check-"):
            pass
    except OSError as error:
        return f"cannot write into {directory}: {error.strerror or error}"
    if not os.access(directory, os.W_OK | os.X_OK):
        return f"cannot write into {directory}: permission denied"
    return None


def nonnegative_float(text: str) -> float:
    """A finite number >= 0; nan and inf are refused."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return value


def usage_error(message: str) -> Exception:
    """A :class:`sim_bridge.validation.UsageError` (imported on use; see the module docstring)."""
    from sim_bridge.validation import UsageError

    return UsageError(message)
