"""Reliability probes: bad input against every config file, the CLI, output paths and messages.

Each probe feeds one bad (or borderline) input and classifies what happened:

- ``clear error``: an expected error type whose message names the file and key (configs), the option
  (CLI: exit code 2, one line on stderr, no traceback) or the message field (messages);
- ``correct behaviour``: the input is valid and what it does was checked (e.g. null switches a filter off);
- ``traceback``: an unexpected exception type, or a CLI traceback;
- ``silent acceptance``: an invalid value was accepted.

``python tests/reliability/probes.py`` runs them all (config and message probes in-process, CLI probes as
subprocesses of ``python -m vtdp_ros.cli``) and writes the table to docs/reliability.md;
tests/reliability/test_reliability_probes.py runs the same catalogue under pytest.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

CLEAR = "clear error"
CORRECT = "correct behaviour"
TRACEBACK = "traceback"
SILENT = "silent acceptance"
PENDING = "not probed here"
REFUSED = "valid input refused"
UNCLEAR = "unclear error"       # one line and exit 2, but the message does not name the file / option
GOOD = (CLEAR, CORRECT)


@dataclasses.dataclass
class Result:
    outcome: str
    message: str


@dataclasses.dataclass
class Probe:
    name: str
    group: str                      # config / cli / path / message / data safety
    command: str                    # what was fed in, as a user would write it
    run: Callable[[], Result]
    slow: bool = False              # a subprocess or a simulated episode (pytest runs these selectively)


# ---- config probes -------------------------------------------------------------------------------------
@contextlib.contextmanager
def config_copy() -> Iterator[Path]:
    """A private copy of config/ selected through $VTDP_CONFIG_DIR (every loader reads it)."""
    with tempfile.TemporaryDirectory(prefix="vtdp-probe-") as tmp:
        directory = Path(tmp) / "config"
        shutil.copytree(REPO / "config", directory, ignore=shutil.ignore_patterns("policy"))
        saved = os.environ.get("VTDP_CONFIG_DIR")
        os.environ["VTDP_CONFIG_DIR"] = str(directory)
        try:
            yield directory
        finally:
            if saved is None:
                os.environ.pop("VTDP_CONFIG_DIR", None)
            else:
                os.environ["VTDP_CONFIG_DIR"] = saved


def set_key(data: dict[str, Any], key: str, value: Any) -> None:
    """``a.b[0].c`` = value; the special value DELETE removes the key."""
    parts: list[Any] = []
    for part in key.split("."):
        while "[" in part:
            name, rest = part.split("[", 1)
            if name:
                parts.append(name)
            index, part = rest.split("]", 1)
            parts.append(int(index))
        if part:
            parts.append(part)
    node = data
    for part in parts[:-1]:
        node = node[part]
    if value is DELETE:
        del node[parts[-1]]
    else:
        node[parts[-1]] = value


DELETE = object()


def _loaders() -> dict[str, Callable[[Path], Any]]:
    from sim_bridge.config import load_cell_config
    from sim_bridge.skill_envs.base import load_skill_config
    from sim_bridge.tasks.config import load_task_config
    from vtdp_ros.datagen.recording import load_datagen_config
    from vtdp_ros.graph.config import load_graph, load_safety
    from vtdp_ros.planner.knowledge_base import load_vask_config
    from vtdp_ros.skills.executor import load_executor_config
    from vtdp_ros.skills.library import load_skill_library

    def skill_training(d: Path) -> Any:
        # every skill the file defines (a new skill's keys must be checked too), read with the plain YAML loader
        import yaml

        skills = (yaml.safe_load((d / "skill_training.yaml").read_text()) or {}).get("skills") or {}
        names = list(skills) if isinstance(skills, dict) else []
        return [load_skill_config(s) for s in names or ("grasp", "move", "rotate", "lateral_move", "horizontal_pull")]

    return {
        "safety.yaml": lambda d: load_safety(d / "safety.yaml"),
        "graphs/sim.yaml": lambda d: load_graph(d / "graphs" / "sim.yaml"),
        "graphs/sim_lockstep.yaml": lambda d: load_datagen_config(d / "datagen.yaml"),  # via merger_graph
        "datagen.yaml": lambda d: load_datagen_config(d / "datagen.yaml"),
        "robot.yaml": lambda d: load_cell_config(d),
        "sensors.yaml": lambda d: load_cell_config(d),
        "executor.yaml": lambda d: load_executor_config(d / "executor.yaml"),
        "tasks/OS.yaml": lambda d: load_task_config("OS", d / "tasks"),
        "tasks/PB.yaml": lambda d: load_task_config("PB", d / "tasks"),
        "skill_training.yaml": skill_training,
        "vask.yaml": lambda d: load_vask_config(d / "vask.yaml"),
        "skills.yaml": lambda d: load_skill_library(d / "skills.yaml"),
    }


def expected_error(error: BaseException) -> bool:
    """The error types a caller may expect from a loader (what the CLI reports as one line)."""
    from sim_bridge.validation import VtdpError

    return isinstance(error, (VtdpError, ValueError, FileNotFoundError, PermissionError))


def run_config(file: str, mutate: Callable[[Path], None], *, expect_error: bool,
               names: tuple[str, ...] = (), check: Callable[[Any], str | None] | None = None) -> Result:
    """Load the configs after ``mutate(config_dir)``; classify. ``names``: words the error must contain."""
    with config_copy() as directory:
        mutate(directory)
        try:
            loaded = _loaders()[file](directory)
        except Exception as error:  # noqa: BLE001 - classified here
            message = " ".join(str(error).split())
            if not expected_error(error):
                return Result(TRACEBACK, f"{type(error).__name__}: {message}")
            if not expect_error:
                return Result(REFUSED, message)
            missing = [n for n in names if n not in message]
            if missing:
                return Result(UNCLEAR, f"does not name {missing}: {message}")
            return Result(CLEAR, message)
        if expect_error:
            return Result(SILENT, "loaded without an error")
        problem = check(loaded) if check is not None else None
        if problem:
            return Result(SILENT, problem)
        return Result(CORRECT, "loaded; " + (check.__doc__ or "valid").strip())


def value_probe(file: str, key: str, value: Any, *, expect_error: bool = True,
                check: Callable[[Any], str | None] | None = None, name: str | None = None) -> Probe:
    """``key: value`` in ``file`` (the YAML document is re-dumped, so NaN is written as .nan)."""
    shown = "(deleted)" if value is DELETE else yaml.safe_dump(value, default_flow_style=True).strip()
    shown = shown.removesuffix("\n...").removesuffix(" ...")

    def mutate(directory: Path) -> None:
        path = directory / file
        data = yaml.safe_load(path.read_text())
        set_key(data, key, value if value is DELETE else copy.deepcopy(value))
        path.write_text(yaml.safe_dump(data, sort_keys=False))

    base = Path(file).name
    leaf = key.split(".")[-1].split("[")[0]
    return Probe(name or f"{base}: {key} = {shown}", "config", f"config/{file}: {key}: {shown}",
                 lambda: run_config(file, mutate, expect_error=expect_error, names=(base, leaf), check=check))


def text_probe(file: str, description: str, edit: Callable[[str], str], names: tuple[str, ...] = ()) -> Probe:
    def mutate(directory: Path) -> None:
        path = directory / file
        path.write_text(edit(path.read_text()))

    base = Path(file).name
    return Probe(f"{base}: {description}", "config", f"config/{file}: {description}",
                 lambda: run_config(file, mutate, expect_error=True, names=(base, *names)))


def _null_filter_check(config: Any) -> str | None:
    """the mean-force filter is off: a successful 7 N mean (9 N peak) episode is kept, a 12 N peak is not"""
    from vtdp_ros.datagen.filtering import PEAK_FORCE, judge

    if config.max_mean_contact_force_n is not None:
        return f"max_mean_contact_force_n is {config.max_mean_contact_force_n}, not None"
    limits = config.max_mean_contact_force_n, config.max_peak_contact_force_n
    kept, peak = judge(True, 7.0, 9.0, *limits), judge(True, 7.0, 12.0, *limits)
    return None if kept is None and peak == PEAK_FORCE else f"judged {kept!r} / {peak!r}"


def _segment_none_check(config: Any) -> str | None:
    """move_max_segment_m is None (one Move goal, the documented ablation)"""
    return None if config.move_max_segment_m is None else f"got {config.move_max_segment_m}"


def _shipped_safety_clips(config: Any) -> str | None:
    """a 0.5 m step is clipped to max_linear_speed_m_s / control_hz"""
    import numpy as np

    from vtdp_ros.graph.safety import filter_action

    filtered = filter_action(np.array([0.5, 0, 0, 0, 0, 0, 0]), config, 0.05)
    step = float(np.linalg.norm(filtered.action[:3]))
    bound = config.max_linear_speed_m_s * 0.05
    return None if math.isclose(step, bound) and "linear_speed" in filtered.flags else f"step {step} m passed"


def config_probes() -> list[Probe]:
    nan, inf = float("nan"), float("inf")
    v = value_probe
    probes = [
        # safety.yaml (the command filter's limits)
        v("safety.yaml", "command.max_linear_speed_m_s", 0.2, expect_error=False, check=_shipped_safety_clips,
          name="safety.yaml: shipped limits clip a 0.5 m step"),
        v("safety.yaml", "command.max_linear_speed_m_s", nan),
        v("safety.yaml", "command.max_linear_speed_m_s", inf),
        v("safety.yaml", "command.max_linear_speed_m_s", -0.2),
        v("safety.yaml", "command.max_linear_speed_m_s", 0),
        v("safety.yaml", "command.max_angular_speed_rad_s", "fast"),
        v("safety.yaml", "command.stale_command_ms", True),
        v("safety.yaml", "contact.max_pad_normal_force_n", DELETE),
        v("safety.yaml", "sensors.stale_sensor_ms", -inf),
        text_probe("safety.yaml", "invalid YAML (unclosed bracket)", lambda t: t + "\nbroken: [1, 2\n", (":",)),
        text_probe("safety.yaml", "top level is a list", lambda t: "- 1\n- 2\n", ("mapping",)),
        # graph configs
        text_probe("graphs/sim.yaml", "invalid YAML (bad indentation)",
                   lambda t: t.replace("timing:", "timing:\n startup: 1\n   x: 2", 1), ("not valid YAML",)),
        v("graphs/sim.yaml", "processes[0].required", "false"),
        v("graphs/sim.yaml", "processes[0].node", 5),
        v("graphs/sim.yaml", "processes", {"a": 1}),
        v("graphs/sim.yaml", "timing.startup_timeout_s", nan),
        v("graphs/sim.yaml", "timing.startup_timeout_s", -1),
        v("graphs/sim.yaml", "proceses", []),
        v("graphs/sim.yaml", "parameters.twin_merger.n_visual", -5),
        # datagen.yaml + the merger settings it reads from its graph
        v("datagen.yaml", "filter.max_mean_contact_force_n", nan),
        v("datagen.yaml", "filter.max_peak_contact_force_n", inf),
        v("datagen.yaml", "filter.max_mean_contact_force_n", 0),
        v("datagen.yaml", "filter.max_peak_contact_force_n", 1.0),
        v("datagen.yaml", "filter.max_mean_contact_force_n", None, expect_error=False, check=_null_filter_check),
        v("datagen.yaml", "recording.tactile_depth_images", "false"),
        v("datagen.yaml", "recording.camera_points_every_n_steps", -1),
        v("datagen.yaml", "recording.camera_points_every_n_steps", 2.5),
        v("datagen.yaml", "recording.merger_graph", "config/graphs/nope.yaml"),
        text_probe("datagen.yaml", "invalid YAML (tab indentation)",
                   lambda t: t.replace("  max_mean", "\tmax_mean", 1), ("not valid YAML",)),
        v("graphs/sim_lockstep.yaml", "parameters.twin_merger.n_visual", -5),
        v("graphs/sim_lockstep.yaml", "parameters.twin_merger.n_tactile", 0),
        v("graphs/sim_lockstep.yaml", "parameters.twin_merger.voxel_m", nan),
        v("graphs/sim_lockstep.yaml", "parameters.twin_merger.crop_box_min_m", [0.9, -0.4, 0.005]),
        # robot.yaml / sensors.yaml
        v("robot.yaml", "control.max_translation_m", nan),
        v("robot.yaml", "control.max_translation_m", 0),
        v("robot.yaml", "control.control_hz", "20"),
        v("robot.yaml", "gripper.max_grip_force_n", -1),
        v("robot.yaml", "ur5.dh_d_m", [0.1, 0.0, 0.0, 0.1, 0.09]),
        v("sensors.yaml", "d415.profile.width", 0),
        v("sensors.yaml", "d415.noise.enabled", "yes"),
        v("sensors.yaml", "gelsight_mini.taxel_grid", [25.5, 20]),
        v("sensors.yaml", "world.gravity_m_s2", inf),
        # executor.yaml
        v("executor.yaml", "policies.force_penalty", "false"),
        v("executor.yaml", "policies.deterministic", 1),
        v("executor.yaml", "binding.place_clearance_m", nan),
        v("executor.yaml", "binding.move_max_segment_m", None, expect_error=False, check=_segment_none_check),
        v("executor.yaml", "settle_steps", -1),
        v("executor.yaml", "objects.OS.block.kind", "rigidd"),
        # task configs
        v("tasks/OS.yaml", "block.mass_kg", [-0.1, 0.2]),
        v("tasks/OS.yaml", "max_steps", 0),
        v("tasks/OS.yaml", "success.rest_speed_m_s", 0),
        v("tasks/PB.yaml", "success.above_bowl_radius_m", nan),
        # skill_training.yaml
        v("skill_training.yaml", "defaults.contact_threshold_n", nan),
        v("skill_training.yaml", "skills.grasp.max_steps", "60"),
        v("skill_training.yaml", "skills.grasp.hold_steps", 0),
        v("skill_training.yaml", "defaults.randomization.object_mass_kg", [0.25, 0.05]),
        v("skill_training.yaml", "defaults.reward.success", "ten"),
        # vask.yaml / skills.yaml (planner knowledge base)
        v("vask.yaml", "vlm.timeout_s", nan),
        v("vask.yaml", "vlm.temperature", 5),
        text_probe("skills.yaml", "invalid YAML (unclosed quote)", lambda t: t + '\nbroken: "abc\n', ("YAML",)),
    ]
    return probes


# ---- CLI probes ----------------------------------------------------------------------------------------
def run_cli(argv: list[str], *, expect_rc: int = 2, must_say: tuple[str, ...] = (), timeout_s: float = 240,
            env: dict[str, str] | None = None) -> Result:
    """``python -m vtdp_ros.cli argv``: an expected failure is exit ``expect_rc`` with an ``error:`` line naming
    ``must_say`` and no traceback."""
    environment = {**os.environ, **(env or {}), "PYTHONPATH": str(REPO)}
    try:
        proc = subprocess.run([sys.executable, "-m", "vtdp_ros.cli", *argv], cwd=REPO, env=environment,
                              capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return Result(TRACEBACK, f"no answer within {timeout_s} s")
    errors = [line for line in proc.stderr.splitlines() if "error:" in line]
    last = errors[-1] if errors else (proc.stderr.strip().splitlines() or [""])[-1]
    if "Traceback (most recent call last)" in proc.stderr:
        return Result(TRACEBACK, f"exit {proc.returncode}: {last}")
    if proc.returncode == 0:
        return Result(SILENT, "exit 0: " + (proc.stdout.strip().splitlines() or [""])[-1][:200])
    if proc.returncode != expect_rc or not errors:
        return Result(TRACEBACK, f"exit {proc.returncode} (expected {expect_rc}): {last}")
    missing = [w for w in must_say if w not in last]
    if missing:
        return Result(UNCLEAR, f"does not name {missing}: {last}")
    return Result(CLEAR, f"exit {proc.returncode}: {last}")


class Scratch:
    """Files and folders the CLI probes point at (created once per run)."""

    def __init__(self) -> None:
        self.root = Path(tempfile.mkdtemp(prefix="vtdp-cli-probe-"))
        self.file = self.root / "a_file.txt"
        self.file.write_text("not a folder\n")
        self.empty_models = self.root / "empty_models"
        self.empty_models.mkdir()
        self.bad_yaml = self.root / "bad.yaml"
        self.bad_yaml.write_text("filter: {max_mean_contact_force_n: 5\nrecording: [\n")
        self.nan_datagen = self.root / "nan_datagen.yaml"
        data = yaml.safe_load((REPO / "config" / "datagen.yaml").read_text())
        data["filter"]["max_mean_contact_force_n"] = float("nan")
        self.nan_datagen.write_text(yaml.safe_dump(data))
        self.fake_zip = self.root / "policy.zip"
        self.fake_zip.write_text("not a zip\n")
        self.not_png = self.root / "scene.png"
        self.not_png.write_text("not an image\n")
        self.bagless_manifest = self.root / "bagless" / "manifest.json"
        self.bagless_manifest.parent.mkdir()
        self.bagless_manifest.write_text('{"version": 1, "episodes": [{"kept": true, "seed": 1}]}\n')

    def close(self) -> None:
        shutil.rmtree(self.root, ignore_errors=True)


def cli_probes(s: Scratch) -> list[Probe]:
    def c(name: str, argv: list[str], group: str = "cli", slow: bool = False, **kwargs: Any) -> Probe:
        return Probe(name, group, "vtdp " + " ".join(argv), lambda: run_cli(argv, **kwargs), slow=slow)

    lb = ["--loopback"]
    return [
        c("skills eval --episodes 0", ["skills", "eval", "--skill", "grasp", "--episodes", "0"],
          must_say=("--episodes",)),
        c("skills eval --episodes negative", ["skills", "eval", "--skill", "grasp", "--episodes", "-5"],
          must_say=("--episodes",)),
        c("skills eval --models-dir missing", ["skills", "eval", "--skill", "grasp", "--models-dir", "/nope"],
          must_say=("/nope",)),
        c("skills eval: no checkpoint in --models-dir", ["skills", "eval", "--skill", "grasp", "--episodes", "1",
                                                         "--models-dir", str(s.empty_models)],
          must_say=("grasp", "policy.zip"), slow=True),
        c("skills eval --checkpoint not a zip", ["skills", "eval", "--skill", "move", "--episodes", "1",
                                                 "--checkpoint", str(s.fake_zip)],
          must_say=(str(s.fake_zip),), slow=True),
        c("skills eval --seed negative", ["skills", "eval", "--skill", "grasp", "--seed", "-1"], must_say=("--seed",)),
        c("skills train --steps 0", ["skills", "train", "--skill", "grasp", "--steps", "0"], must_say=("--steps",)),
        c("skills report --out is a file", ["skills", "report", "--out", str(s.file)], must_say=("--out",),
          group="path"),
        c("datagen --episodes 0", ["datagen", "--task", "OS", "--episodes", "0", *lb], must_say=("--episodes",)),
        c("datagen --models-dir missing", ["datagen", "--task", "OS", "--models-dir", "/nope", *lb],
          must_say=("--models-dir", "/nope")),
        c("datagen: every episode fails (no checkpoints)", ["datagen", "--task", "OS", "--episodes", "1", *lb,
                                                           "--models-dir", str(s.empty_models),
                                                           "--out", str(s.root / "dg_empty")],
          expect_rc=1, must_say=("grasp", "policy.zip"), slow=True),
        c("datagen --out is a file", ["datagen", "--task", "OS", "--out", str(s.file), *lb], must_say=("--out",),
          group="path"),
        c("datagen --out on a read-only dir", ["datagen", "--task", "OS", "--out", "/sys/vtdp_out", *lb],
          must_say=("--out", "/sys"), group="path"),
        c("datagen --out under a file", ["datagen", "--task", "OS", "--out", str(s.file / "sub"), *lb],
          must_say=("--out",), group="path"),
        c("datagen --config invalid YAML", ["datagen", "--task", "OS", "--config", str(s.bad_yaml), *lb],
          must_say=("bad.yaml:",)),
        c("datagen --config with a NaN threshold", ["datagen", "--task", "OS", "--config", str(s.nan_datagen), *lb],
          must_say=("max_mean_contact_force_n",)),
        c("datagen --config missing", ["datagen", "--task", "OS", "--config", "/nope.yaml", *lb],
          must_say=("--config",)),
        c("datagen --seed negative", ["datagen", "--task", "OS", "--seed", "-1", *lb], must_say=("--seed",)),
        c("datagen --seed past 2**32", ["datagen", "--task", "OS", "--seed", "4294967295", "--episodes", "2", *lb],
          must_say=("--seed",)),
        c("datagen --task unknown", ["datagen", "--task", "XX", *lb], must_say=("--task",)),
        c("datagen --episodes not a number", ["datagen", "--task", "OS", "--episodes", "many", *lb],
          must_say=("--episodes",)),
        c("vask run --episodes-out is a directory", ["vask", "run", "--task", "OS", *lb, "--episodes-out",
                                                     str(s.root)], must_say=("--episodes-out",), group="path"),
        c("vask run: no checkpoint in --models-dir", ["vask", "run", "--task", "OS", *lb, "--models-dir",
                                                      str(s.empty_models)], must_say=("grasp", "policy.zip"),
          slow=True),
        c("vask run --episodes 0", ["vask", "run", "--task", "OS", *lb, "--episodes", "0"],
          must_say=("--episodes",)),
        c("vask run --executor-config missing", ["vask", "run", "--task", "OS", *lb, "--executor-config",
                                                 "/nope.yaml"], must_say=("--executor-config",)),
        c("vask run --models-dir is a file", ["vask", "run", "--task", "OS", *lb, "--models-dir", str(s.file)],
          must_say=("--models-dir",)),
        c("vask plan --image missing", ["vask", "plan", "--task", "OS", *lb, "--image", "/nope.png"],
          must_say=("--image",)),
        c("vask plan --image not an image", ["vask", "plan", "--task", "OS", *lb, "--image", str(s.not_png)],
          must_say=("scene.png",), slow=True),
        c("tasks check --episodes 0", ["tasks", "check", "--task", "OS", "--episodes", "0"],
          must_say=("--episodes",)),
        c("tasks render --out is a directory", ["tasks", "render", "--task", "OS", "--out", str(s.root)],
          must_say=("--out",), group="path"),
        c("tasks render --width 0", ["tasks", "render", "--task", "OS", "--out", str(s.root / "x.png"),
                                     "--width", "0"], must_say=("--width",)),
        c("tasks render --view unknown", ["tasks", "render", "--task", "OS", "--out", str(s.root / "x.png"),
                                          "--view", "top"], must_say=("view",), slow=True),
        c("demo --out is a file", ["demo", "--out", str(s.file)], must_say=("--out",), group="path"),
        c("bench sim --frames 0", ["bench", "sim", "--frames", "0"], must_say=("--frames",)),
        c("bench graph --duration-s nan", ["bench", "graph", "--duration-s", "nan"], must_say=("--duration-s",)),
        c("no command", [], must_say=("command",)),
        c("datagen --instruction empty with a task", ["datagen", "--task", "OS", "--episodes", "0",
                                                      "--instruction", ""], must_say=("--episodes",)),
        # engineer B's commands (policy datasets and training), probed as they stand
        c("dataset build --manifest missing", ["dataset", "build", "--manifest", "/nope/manifest.json", "--out",
                                               str(s.root / "x.zarr")], must_say=("/nope/manifest.json",)),
        c("dataset build --manifest not JSON", ["dataset", "build", "--manifest", str(s.file), "--out",
                                                str(s.root / "y.zarr")], must_say=(s.file.name,)),
        c("dataset build: kept entry without bag", ["dataset", "build", "--manifest", str(s.bagless_manifest),
                                                    "--out", str(s.root / "z.zarr")], must_say=("bag",)),
        c("dataset build --out is a file", ["dataset", "build", "--manifest", str(s.bagless_manifest), "--out",
                                            str(s.file)], must_say=("--out",)),
        c("policy train --epochs 0", ["policy", "train", "--config", "config/policy/cpu_vtdp.yaml", "--data",
                                      str(s.root), "--out", str(s.root / "run"), "--epochs", "0"],
          must_say=("--epochs",)),
        c("policy eval --workers 0", ["policy", "eval", "--task", "OS", "--method", "vtdp", "--checkpoint",
                                      str(s.file), "--workers", "0"], must_say=("--workers",)),
        c("dataset oracle --episodes 0", ["dataset", "oracle", "--task", "OS", "--episodes", "0", "--out",
                                          str(s.root / "oracle")], must_say=("--episodes",)),
        c("policy eval --checkpoint missing", ["policy", "eval", "--task", "OS", "--method", "vtdp",
                                               "--checkpoint", "/nope.safetensors", "--episodes", "1"],
          must_say=("/nope.safetensors",)),
        c("policy eval --episodes 0", ["policy", "eval", "--task", "OS", "--method", "vtdp", "--checkpoint",
                                       str(s.file), "--episodes", "0"], must_say=("--episodes",)),
        c("policy train --config missing", ["policy", "train", "--config", "/nope.yaml", "--data", "/nope",
                                            "--out", str(s.root / "run")], must_say=("/nope.yaml",)),
        c("invalid YAML in $VTDP_CONFIG_DIR/datagen.yaml", ["datagen", "--task", "OS", "--episodes", "1", *lb],
          must_say=("datagen.yaml:",), env={"VTDP_CONFIG_DIR": str(_broken_config_dir(s))}),
    ]


def _broken_config_dir(s: Scratch) -> Path:
    directory = s.root / "broken_config"
    if not directory.exists():
        shutil.copytree(REPO / "config", directory)
        path = directory / "datagen.yaml"
        path.write_text(path.read_text().replace("filter:", "filter: [", 1))
    return directory


# ---- message probes ------------------------------------------------------------------------------------
def run_message(build: Callable[[], Any], *, expect_error: bool = True,
                check: Callable[[Any], str | None] | None = None) -> Result:
    from msgs_py.errors import MessageFormatError

    try:
        value = build()
    except MessageFormatError as error:
        return Result(CLEAR if expect_error else REFUSED, str(error))
    except Exception as error:  # noqa: BLE001 - classified here
        return Result(TRACEBACK, f"{type(error).__name__}: {error}")
    if expect_error:
        return Result(SILENT, f"accepted: {value!r}"[:200])
    problem = check(value) if check is not None else None
    return Result(SILENT, problem) if problem else Result(CORRECT, (check.__doc__ or "accepted").strip())


def _cloud(**changes: Any) -> Any:
    import numpy as np

    from msgs_py import pointcloud2

    msg = pointcloud2.xyz_to_msg(np.array([[0.1, 0.2, 0.3], [np.nan, 0.0, 0.0], [1.0, 1.0, 1.0]], np.float32),
                                 "base")
    for key, value in changes.items():
        setattr(msg, key, value)
    return msg


def _decode(text: str) -> Callable[[], Any]:
    def build() -> Any:
        from msgs_py import semantic

        return semantic.decode(text)

    return build


def _xyz(msg_factory: Callable[[], Any], nan_policy: str = "drop") -> Callable[[], Any]:
    def build() -> Any:
        from msgs_py import pointcloud2

        return pointcloud2.msg_to_xyz(msg_factory(), nan_policy=nan_policy)

    return build


def _nan_dropped(xyz: Any) -> str | None:
    """the NaN point is dropped, the two finite ones kept"""
    return None if xyz.shape == (2, 3) else f"got shape {xyz.shape}"


def _bad_field_offset() -> Any:
    from sensor_msgs.msg import PointField

    msg = _cloud()
    msg.fields = [PointField(name="x", offset=0, datatype=7, count=1), PointField(name="y", offset=4, datatype=7,
                  count=1), PointField(name="z", offset=20, datatype=7, count=1)]
    return msg


def _unknown_datatype() -> Any:
    from sensor_msgs.msg import PointField

    msg = _cloud()
    msg.fields = [PointField(name="x", offset=0, datatype=42, count=1)]
    return msg


def message_probes() -> list[Probe]:
    plan = {"kind": "skill_plan", "version": 1, "plan_id": "p", "instruction": "stack",
            "steps": [{"skill": "grasp", "params": {"target_object": "block"}}]}

    def with_(**changes: Any) -> str:
        return json.dumps({**plan, **changes})

    def m(name: str, command: str, build: Callable[[], Any], **kwargs: Any) -> Probe:
        return Probe(name, "message", command, lambda: run_message(build, **kwargs))

    deep = "[" * 100_000 + "]" * 100_000
    return [
        m("semantic: not JSON", "decode('{plan')", _decode("{plan")),
        m("semantic: JSON array", "decode('[1, 2]')", _decode("[1, 2]")),
        m("semantic: kind is a list", "decode('{\"kind\": [1]}')", _decode('{"kind": [1]}')),
        m("semantic: unknown kind", "decode('{\"kind\": \"plan\"}')", _decode('{"kind": "plan", "version": 1}')),
        m("semantic: version true", "SkillPlan with version: true", _decode(with_(version=True))),
        m("semantic: version 2", "SkillPlan with version: 2", _decode(with_(version=2))),
        m("semantic: NaN parameter", "SkillPlan params {target_lift_m: NaN}",
          _decode(with_(steps=[{"skill": "grasp", "params": {"target_lift_m": float("nan")}}]))),
        m("semantic: Infinity in a number field", "EpisodeEvent seed: Infinity",
          _decode('{"kind": "episode_event", "version": 1, "event": "start", "episode_id": "e", "seed": Infinity}')),
        m("semantic: steps not a list", "SkillPlan steps: \"grasp\"", _decode(with_(steps="grasp"))),
        m("semantic: step without skill", "SkillPlan steps: [{}]", _decode(with_(steps=[{}]))),
        m("semantic: unknown field", "SkillPlan with colour: red", _decode(with_(colour="red"))),
        m("semantic: wrong state", "SkillStatus state: done",
          _decode('{"kind": "skill_status", "version": 1, "plan_id": "p", "step_index": 0, "skill": "grasp", '
                  '"state": "done"}')),
        m("semantic: step_index a bool", "SkillStatus step_index: true",
          _decode('{"kind": "skill_status", "version": 1, "plan_id": "p", "step_index": true, "skill": "grasp", '
                  '"state": "running"}')),
        m("semantic: 100k-deep nesting", "decode('[' * 100000 + ']' * 100000)", _decode(deep)),
        m("PointCloud2: data too short", "xyz cloud with data cut to 5 bytes", _xyz(lambda: _cloud(data=b"\0" * 5))),
        m("PointCloud2: point_step 0", "point_step = 0", _xyz(lambda: _cloud(point_step=0))),
        m("PointCloud2: point_step 2**31", "point_step = 2147483648 (numpy's itemsize limit)",
          _xyz(lambda: _cloud(point_step=2**31, row_step=2**31, width=1, height=1))),
        m("PointCloud2: row_step too small", "row_step = 1", _xyz(lambda: _cloud(row_step=1))),
        m("PointCloud2: field beyond point_step", "z at offset 20 of a 12-byte point", _xyz(_bad_field_offset)),
        m("PointCloud2: unknown datatype", "datatype = 42", _xyz(_unknown_datatype)),
        m("PointCloud2: is_dense with NaN, reject", "is_dense = True, a NaN point, nan_policy=reject",
          _xyz(lambda: _cloud(is_dense=True), "reject")),
        m("PointCloud2: NaN point, drop", "a NaN point, nan_policy=drop", _xyz(_cloud), expect_error=False,
          check=_nan_dropped),
    ]


# ---- data safety probes (datagen folder lock and leftovers; item 3 of issue 12) -----------------------------
def _lock_live() -> Result:
    from vtdp_ros.datagen.lock import FolderLock, FolderLocked

    with tempfile.TemporaryDirectory(prefix="vtdp-data-probe-") as tmp:
        with FolderLock(Path(tmp), "vtdp datagen run"):
            try:
                FolderLock(Path(tmp), "vtdp datagen run").acquire()
            except FolderLocked as error:
                return Result(CLEAR, str(error))
            except Exception as error:  # noqa: BLE001
                return Result(TRACEBACK, f"{type(error).__name__}: {error}")
    return Result(SILENT, "a second live run got the lock")


def _lock_stale() -> Result:
    from vtdp_ros.datagen.lock import FolderLock

    with tempfile.TemporaryDirectory(prefix="vtdp-data-probe-") as tmp:
        with FolderLock(Path(tmp), "vtdp datagen run") as first:
            path = first.path
            content = json.loads(path.read_text())
        dead = subprocess.Popen([sys.executable, "-c", "pass"])
        dead.wait()
        content["pid"] = dead.pid
        path.write_text(json.dumps(content))
        try:
            with FolderLock(Path(tmp), "vtdp datagen run", warn=lambda *_: None):
                return Result(CORRECT, f"a stale lock (pid {dead.pid} gone) is taken over")
        except Exception as error:  # noqa: BLE001
            return Result(TRACEBACK, f"{type(error).__name__}: {error}")


def _partial_junk() -> Result:
    from vtdp_ros.graph.bagging import recover_partials

    with tempfile.TemporaryDirectory(prefix="vtdp-data-probe-") as tmp:
        out = Path(tmp)
        leftover = out / ".partial" / "OS_seed00000"
        leftover.mkdir(parents=True)
        (leftover / "OS_seed00000_0.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\0" * 40)
        try:
            found = recover_partials(out, out / "rejected")
        except Exception as error:  # noqa: BLE001
            return Result(TRACEBACK, f"{type(error).__name__}: {error}")
        if (out / ".partial").exists() and any((out / ".partial").iterdir()):
            return Result(SILENT, "the torn bag is still under .partial/")
        return Result(CORRECT, "; ".join(f"{f.episode_id}: {f.action} ({f.detail})" for f in found) or "removed")


def _signal_datagen(signum: int) -> Result:
    """Signal a recording `vtdp datagen` once its bag is open: exit within 10 s, the bag readable in
    rejected/ with a manifest entry 'interrupted'."""
    from vtdp_ros.graph.bagging import read_counts

    with tempfile.TemporaryDirectory(prefix="vtdp-data-probe-") as tmp:
        out = Path(tmp) / "out"
        proc = subprocess.Popen([sys.executable, "-m", "vtdp_ros.cli", "datagen", "--task", "OS", "--episodes", "1",
                                 "--loopback", "--out", str(out)], cwd=REPO, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(REPO)})
        try:
            deadline = time.monotonic() + 180
            while time.monotonic() < deadline and proc.poll() is None:
                partial = out / ".partial"
                if partial.is_dir() and any(partial.iterdir()):
                    break
                time.sleep(0.1)
            else:
                return Result(TRACEBACK, f"no bag opened (exit {proc.poll()}): {proc.stderr.read()[-300:]}")
            time.sleep(1.0)  # into the episode, not at its first write
            proc.send_signal(signum)
            sent = time.monotonic()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                return Result(TRACEBACK, "still running 30 s after the signal")
            took = time.monotonic() - sent
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        stderr = proc.stderr.read()
        if "Traceback (most recent call last)" in stderr:
            return Result(TRACEBACK, stderr.strip().splitlines()[-1])
        entries = json.loads((out / "manifest.json").read_text())["episodes"] if (out / "manifest.json").exists() \
            else []
        interrupted = [e for e in entries if e.get("reject_reason") == "interrupted" and e.get("bag")]
        if not interrupted:
            return Result(SILENT, f"no 'interrupted' manifest entry with a bag (exit {proc.returncode})")
        counts = read_counts(out / interrupted[0]["bag"])
        if took > 10:
            return Result(SILENT, f"exit took {took:.1f} s (> 10 s)")
        leftovers = list((out / ".partial").iterdir()) if (out / ".partial").is_dir() else []
        if leftovers:
            return Result(SILENT, f"left under .partial/: {leftovers}")
        return Result(CORRECT, f"exit {proc.returncode} after {took:.1f} s; {interrupted[0]['bag']} readable "
                               f"({sum(counts.values())} messages), manifest says interrupted")


def data_probes() -> list[Probe]:
    import signal as signals

    pending = "engineer D's item 4 (process lifetime); see tests/graph"
    return [
        Probe("datagen: second live run into one folder", "data safety", "two FolderLocks on one folder", _lock_live),
        Probe("datagen: stale lock of a dead process", "data safety", "lock file naming a finished pid", _lock_stale),
        Probe("datagen: torn bag left in .partial/", "data safety", "8-byte MCAP stub under .partial/",
              _partial_junk),
        Probe("datagen: SIGTERM during an episode", "data safety", "kill -TERM <vtdp datagen> while recording",
              lambda: _signal_datagen(signals.SIGTERM), slow=True),
        Probe("datagen: Ctrl-C during an episode", "data safety", "kill -INT <vtdp datagen> while recording",
              lambda: _signal_datagen(signals.SIGINT), slow=True),
        Probe("launcher: kill -9", "processes", "kill -9 <launcher>", lambda: Result(PENDING, pending)),
    ]


# ---- table ---------------------------------------------------------------------------------------------
def all_probes(scratch: Scratch) -> list[Probe]:
    return [*config_probes(), *cli_probes(scratch), *message_probes(), *data_probes()]


def markdown(rows: list[tuple[Probe, Result, float]], command: str) -> str:
    temp = re.compile(re.escape(tempfile.gettempdir()) + r"/vtdp-(?:[a-z]+-)+[A-Za-z0-9_]+")

    def cell(text: str) -> str:
        # the probes' scratch folders as <tmp>: the table is the same from run to run
        return temp.sub("<tmp>", text).replace("|", "\\|").replace("\n", " ")[:300]

    lines = ["# Reliability probes", "",
             "Bad input, tried as a new user would, against every config file, the `vtdp` commands, output paths",
             "and the messages (issue 12). Generated by `" + command + "` (do not edit by hand).",
             "Outcomes: **clear error** (an expected error naming the file and key / the option / the field; CLI:",
             "exit 2, one `error:` line on stderr, no traceback), **correct behaviour** (valid input, behaviour",
             "checked), **unclear error** (one line, exit 2, but the file / option is not named), **traceback**",
             "(an unexpected exception type, or a CLI traceback), **silent acceptance** (an invalid value accepted),",
             "**valid input refused**.", "",
             "| # | probe | command / input | outcome | message |", "|---|---|---|---|---|"]
    for index, (probe, result, _seconds) in enumerate(rows, 1):
        lines.append(f"| {index} | {cell(probe.name)} | `{cell(probe.command)}` | {result.outcome} | "
                     f"{cell(result.message)} |")
    counts = {o: sum(r.outcome == o for _, r, _ in rows)
              for o in (CLEAR, CORRECT, UNCLEAR, TRACEBACK, SILENT, REFUSED, PENDING)}
    probed = len(rows) - counts[PENDING]
    lines += ["", f"**Totals** over {probed} probes: clear errors {counts[CLEAR]}, correct behaviour "
              f"{counts[CORRECT]}, unclear errors {counts[UNCLEAR]}, tracebacks {counts[TRACEBACK]}, "
              f"silent acceptances {counts[SILENT]}, "
              f"valid input refused {counts[REFUSED]}"
              + (f"; {counts[PENDING]} row(s) not probed here" if counts[PENDING] else "") + ".", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "reliability.md")
    parser.add_argument("--fast", action="store_true", help="skip the slow probes (episodes, model loading)")
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    scratch = Scratch()
    rows = []
    try:
        for probe in all_probes(scratch):
            if args.fast and probe.slow:
                continue
            started = time.perf_counter()
            result = probe.run()
            rows.append((probe, result, time.perf_counter() - started))
            print(f"{result.outcome:<18} {probe.name}: {result.message[:150]}", flush=True)
    finally:
        scratch.close()
    args.out.write_text(markdown(rows, "python tests/reliability/probes.py"))
    bad = [p.name for p, r, _ in rows if r.outcome in (TRACEBACK, SILENT, REFUSED, UNCLEAR)]
    print(f"wrote {args.out}: {len(rows)} rows, {len(bad)} not a clear error or correct behaviour", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
