"""The CLI's error handling: checked argument types, output paths, the top-level handler, infra exits."""

from __future__ import annotations

import argparse
import errno
import json
import subprocess
import sys
from pathlib import Path

import pytest

from sim_bridge.validation import ConfigError, UsageError
from vtdp_ros import arguments, cli
from vtdp_ros.commands import datagen as datagen_command

REPO = Path(__file__).resolve().parents[2]


def _main_with(func, capsys) -> tuple[int, str]:  # noqa: ANN001 - a command function
    """Run cli.main with the `tasks list` parser whose function is replaced by ``func``."""
    parser = cli.build_parser()
    args = parser.parse_args(["tasks", "list"])
    args.func = func
    original = cli.build_parser

    class _Fixed:
        def parse_args(self, argv):  # noqa: ANN001, ANN202
            return args

    cli.build_parser = lambda: _Fixed()
    try:
        rc = cli.main([])
    finally:
        cli.build_parser = original
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("error", [
    ConfigError("safety.yaml: command.max_linear_speed_m_s: expected a finite number > 0, got nan"),
    UsageError("--out: cannot write into /sys"),
    ValueError("bad value\nspread over lines"),
    FileNotFoundError(errno.ENOENT, "No such file or directory", "/nope/x.yaml"),
    PermissionError(errno.EACCES, "Permission denied", "/root/x"),
    IsADirectoryError(errno.EISDIR, "Is a directory", "/tmp"),
])
def test_expected_failures_are_one_line_exit_2(error: Exception, capsys) -> None:
    def fail(_args):  # noqa: ANN001, ANN202
        raise error

    rc, err = _main_with(fail, capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vtdp tasks list: error: ")
    assert "Traceback" not in err
    if isinstance(error, OSError):
        assert error.filename in lines[0] and error.strerror in lines[0]


def test_a_bug_keeps_its_traceback_and_asks_for_a_report(capsys) -> None:
    def bug(_args):  # noqa: ANN001, ANN202
        return {}["missing"]

    rc, err = _main_with(bug, capsys)
    assert rc == cli.EXIT_BUG
    assert "Traceback (most recent call last)" in err and "KeyError" in err
    assert "please report it" in err


def test_ctrl_c_exits_130(capsys) -> None:
    def interrupted(_args):  # noqa: ANN001, ANN202
        raise KeyboardInterrupt

    rc, err = _main_with(interrupted, capsys)
    assert rc == 130 and "interrupted" in err and "Traceback" not in err


def test_skills_eval_episodes_zero_exits_2_before_any_work(tmp_path: Path) -> None:
    models = tmp_path / "models"
    models.mkdir()
    proc = subprocess.run([sys.executable, "-m", "vtdp_ros.cli", "skills", "eval", "--skill", "grasp",
                           "--episodes", "0", "--models-dir", str(models)], cwd=REPO, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "vtdp skills eval: error: argument --episodes: expected an integer >= 1, got '0' (see vtdp skills eval --help)"]
    assert not any(models.iterdir())  # nothing written (no eval.json)


@pytest.mark.parametrize("text, ok", [("1", True), ("7", True), ("0", False), ("-5", False), ("1.5", False),
                                      ("", False), ("ten", False), ("1e3", False)])
def test_positive_int(text: str, ok: bool) -> None:
    if ok:
        assert arguments.positive_int(text) == int(text)
    else:
        with pytest.raises(argparse.ArgumentTypeError, match="integer"):
            arguments.positive_int(text)


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "0", "-1", "x"])
def test_positive_float_refuses(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError):
        arguments.positive_float(text)


def test_seed_range() -> None:
    assert arguments.seed("0") == 0 and arguments.seed(str(arguments.MAX_SEED)) == arguments.MAX_SEED
    for text in ("-1", str(arguments.MAX_SEED + 1)):
        with pytest.raises(argparse.ArgumentTypeError, match="seed"):
            arguments.seed(text)


def test_output_paths(tmp_path: Path) -> None:
    a_file = tmp_path / "f.txt"
    a_file.write_text("x")
    assert arguments.output_dir(str(tmp_path / "new" / "deeper")) == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()  # checking creates nothing
    assert arguments.output_file(str(tmp_path / "out.json")) == tmp_path / "out.json"
    with pytest.raises(argparse.ArgumentTypeError, match="not a directory"):
        arguments.output_dir(str(a_file))
    with pytest.raises(argparse.ArgumentTypeError, match="not a directory"):
        arguments.output_dir(str(a_file / "sub"))
    with pytest.raises(argparse.ArgumentTypeError, match="is a directory"):
        arguments.output_file(str(tmp_path))
    with pytest.raises(UsageError, match="out_root: .* not a directory"):
        arguments.check_output_dir(a_file, "out_root")
    assert not list(tmp_path.glob(".vtdp-write-check-*"))


@pytest.mark.skipif(not Path("/sys").is_dir(), reason="needs /sys")
def test_output_dir_on_a_read_only_tree() -> None:
    # /sys refuses new files even for root (chmod-based read-only dirs do not stop root)
    with pytest.raises(argparse.ArgumentTypeError, match="cannot write into /sys"):
        arguments.output_dir("/sys/vtdp_out")


def test_input_paths(tmp_path: Path) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match="no such directory: /nope"):
        arguments.existing_dir("/nope")
    with pytest.raises(argparse.ArgumentTypeError, match="not a directory"):
        arguments.existing_dir(__file__)
    with pytest.raises(argparse.ArgumentTypeError, match="no such file"):
        arguments.existing_file(str(tmp_path / "x.yaml"))
    with pytest.raises(argparse.ArgumentTypeError, match="not a file"):
        arguments.existing_file(str(tmp_path))


def _manifest(out: Path, reasons: list[str]) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    episodes = [{"episode_id": f"OS_seed{i:05d}", "reject_reason": r,
                 "failure": "CheckpointError: no checkpoint for skill 'grasp' at m/grasp/force_penalty/policy.zip"
                 if r == "execution_error" else None} for i, r in enumerate(reasons)]
    (out / "manifest.json").write_text(json.dumps({"episodes": episodes}))
    rejected: dict[str, int] = {}
    for r in reasons:
        if r:
            rejected[r] = rejected.get(r, 0) + 1
    return {"episodes": len(reasons), "rejected": rejected}


def test_datagen_exits_1_when_every_episode_failed_to_execute(tmp_path: Path, capsys) -> None:
    figures = _manifest(tmp_path / "a", ["execution_error", "execution_error"])
    assert datagen_command._infrastructure_exit(figures, tmp_path / "a") == 1
    err = capsys.readouterr().err
    assert "all 2 episode(s) failed to execute" in err and "grasp" in err and "policy.zip" in err


@pytest.mark.parametrize("reasons", [["execution_error", None], ["execution_error", "task_failed"], [None]])
def test_datagen_exits_0_when_an_episode_ran(tmp_path: Path, reasons: list) -> None:
    figures = _manifest(tmp_path / "b", reasons)
    assert datagen_command._infrastructure_exit(figures, tmp_path / "b") == 0
