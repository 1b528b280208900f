"""`vtdp` command line. Each module in vtdp_ros/commands/ contributes one top-level subcommand.

A command module defines ``register(subparsers) -> None`` which adds its parser and sets
``func=callable(args) -> int`` on it. Keeping commands in separate modules lets each part of the
project own its CLI without touching this file.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import pkgutil
import sys
import traceback
import typing

from vtdp_ros import commands as _commands_pkg


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``vtdp datagen: error: argument --episodes: ...``), exit code 2;
    subcommand parsers inherit the class."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="vtdp", description="VT-DP: gentle manipulation on ROS 2")
    subparsers = parser.add_subparsers(dest="command", required=True)
    with _native_banners_silenced():
        for module_info in sorted(pkgutil.iter_modules(_commands_pkg.__path__), key=lambda m: m.name):
            module = importlib.import_module(f"{_commands_pkg.__name__}.{module_info.name}")
            module.register(subparsers)
    return parser


@contextlib.contextmanager
def _native_banners_silenced() -> typing.Iterator[None]:
    """Send what C extensions print on import (PyBullet's build banner, when a command module's imports
    reach sim_bridge) to /dev/null, so that a bad argument leaves exactly one line on stderr. Python-level
    errors are exceptions and still surface."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = os.dup(1), os.dup(2)
    except (OSError, ValueError):  # no real file descriptors (embedded use)
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


EXIT_USAGE = 2        # bad input: arguments, config files, paths (as argparse uses it)
EXIT_BUG = 70         # EX_SOFTWARE: an unexpected exception, i.e. a bug
EXIT_INTERRUPTED = 130
REPORT_HINT = ("this is a bug in vtdp, not in your input: please report it with the command line and the "
               "traceback above")


def expected_failure(error: BaseException) -> bool:
    """Failures of the input or the environment (one line, exit 2), as opposed to bugs (traceback).

    The project's error types (sim_bridge.validation.VtdpError: ConfigError, UsageError), ValueError
    (every typed error of the project derives from it: CheckpointError, PlanBindingError, ...), YAML
    errors, and OSErrors about a path or the network.
    """
    # looked up, not imported: importing sim_bridge loads PyBullet, whose banner would precede the error line
    validation, yaml = sys.modules.get("sim_bridge.validation"), sys.modules.get("yaml")
    if isinstance(error, ValueError):
        return True
    if validation is not None and isinstance(error, validation.VtdpError):
        return True
    if yaml is not None and isinstance(error, yaml.YAMLError):
        return True
    if isinstance(error, OSError):
        return error.filename is not None or isinstance(error, (ConnectionError, TimeoutError))
    return False


def error_line(command: str, error: BaseException) -> str:
    """One line: ``vtdp <command>: error: <message>`` (an OSError with its path and reason)."""
    if isinstance(error, OSError) and error.filename is not None and error.strerror:
        message = f"{error.strerror}: {error.filename}"
    else:
        message = str(error) or type(error).__name__
    return f"vtdp {command}: error: " + " ".join(message.split())


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    command = " ".join(part for part in (args.command, *(getattr(args, key, None) for key in vars(args)
                                                        if key.endswith("_command"))) if part)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(f"vtdp {command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # stdout closed by the reader (`vtdp ... | head`): nothing left to tell anyone
        sys.stderr.close()
        return 1
    except Exception as error:  # noqa: BLE001 - the one place that sorts expected failures from bugs
        if expected_failure(error):
            print(error_line(command, error), file=sys.stderr)
            return EXIT_USAGE
        traceback.print_exc()
        print(f"vtdp {command}: internal error ({type(error).__name__}); {REPORT_HINT}", file=sys.stderr)
        return EXIT_BUG


if __name__ == "__main__":
    sys.exit(main())
