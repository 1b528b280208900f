"""Fuzzing (hypothesis): adversarial config values per loader, CLI arguments and messages.

Property for every input: the code either accepts it (and then it is valid by the rules below) or raises
the project's expected error type naming the problem; never another exception type (a traceback), never
an invalid value accepted (a silent acceptance). Deterministic (derandomize, no example database) and
bounded (max_examples per test) so the folder stays well under 90 s.

Rules checked on acceptance, for the keys a loader types strictly:
- a NaN or infinite number anywhere is never accepted;
- a key that holds a boolean accepts only booleans ("false", 0, null are errors);
- a key that holds a number accepts only numbers (not strings, lists, booleans; null only where allowed).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim_bridge.validation import ConfigError
from tests.reliability import probes as P

# VTDP_FUZZ_EXAMPLES / VTDP_FUZZ_CONFIG_EXAMPLES raise the bounds for a longer bug hunt (same seedless determinism)
FUZZ = settings(derandomize=True, database=None, deadline=None,
                max_examples=int(os.environ.get("VTDP_FUZZ_EXAMPLES", "30")),
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
CONFIG_FUZZ = settings(FUZZ, max_examples=int(os.environ.get("VTDP_FUZZ_CONFIG_EXAMPLES", "30")))
REPO = Path(__file__).resolve().parents[2]

ADVERSARIAL = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, -1, 0, -0.0, 1e308, -1e308, 2.5, 10**30, "false", "true",
                     "no", "", "abc", "1.0", None, [], {}, True, False, [math.nan], {"a": 1}, [1, 2, 3]]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**40), max_value=2**40),
    st.text(max_size=6),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
)

# file -> (loaders to run, key prefixes typed loosely: free-form ROS parameters, SB3 kwargs, prose)
LOOSE = {
    "safety.yaml": (),
    "robot.yaml": (),
    "sensors.yaml": (),
    "datagen.yaml": ("version",),
    "executor.yaml": ("version",),
    "tasks/OS.yaml": (),
    "tasks/CP.yaml": (),
    "skill_training.yaml": ("defaults.sac",),
    "graphs/sim.yaml": ("parameters", "ros_env", "name"),
    "graphs/sim_lockstep.yaml": (),  # through the datagen loader: only STRICT_ONLY below is typed there
    # owned by the planner: only the NaN/inf rule here (its own tests cover its keys)
    "vask.yaml": ("",),
    "skills.yaml": ("",),
}
# files loaded through another file's loader: only these keys are typed strictly
STRICT_ONLY = {"graphs/sim_lockstep.yaml": tuple(f"parameters.twin_merger.{k}" for k in (
    "crop_box_min_m", "crop_box_max_m", "gripper_radius_m", "n_visual", "n_tactile", "prefilter_max_points",
    "voxel_m"))}
NULLABLE = {"datagen.yaml": ("filter.max_mean_contact_force_n", "filter.max_peak_contact_force_n",
                             "filter.max_mean_hand_force_n", "filter.max_peak_hand_force_n"),
            "executor.yaml": ("binding.move_max_segment_m", "binding.lower_into_container_m")}


def _loaders() -> dict[str, Any]:
    from sim_bridge.contacts import load_protective_stop_limits

    loaders = P._loaders()
    loaders["tasks/CP.yaml"] = lambda d: __import__("sim_bridge.tasks.config", fromlist=["x"]).load_task_config(
        "CP", d / "tasks")
    safety = loaders["safety.yaml"]
    loaders["safety.yaml"] = lambda d: (safety(d), load_protective_stop_limits(d))
    return loaders


def _leaves(data: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """(key path, value) of every scalar and every list/mapping in a document, as probes.set_key spells it."""
    out: list[tuple[str, Any]] = []
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    for key, value in items:
        path = f"{prefix}[{key}]" if isinstance(key, int) else (f"{prefix}.{key}" if prefix else str(key))
        out.append((path, value))
        if isinstance(value, (dict, list)):
            out.extend(_leaves(value, path))
    return out


def _non_finite(value: Any) -> bool:
    if isinstance(value, float):
        return not math.isfinite(value)
    if isinstance(value, dict):
        return any(_non_finite(v) for v in value.values())
    if isinstance(value, list):
        return any(_non_finite(v) for v in value)
    return False


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _must_refuse(file: str, key: str, old: Any, new: Any) -> str | None:
    """Why accepting ``new`` in place of ``old`` at ``key`` would be a silent acceptance (None: it may pass)."""
    if _non_finite(new):
        return "a non-finite number"
    def under(prefixes: tuple[str, ...]) -> bool:
        return any(key == p or key.startswith(p + ".") or key.startswith(p + "[") or p == "" for p in prefixes)

    if under(LOOSE[file]) or (file in STRICT_ONLY and not under(STRICT_ONLY[file])):
        return None
    if isinstance(old, bool) and not isinstance(new, bool):
        return "a non-boolean for a boolean key"
    if _number(old) and not _number(new) and not (new is None and key in NULLABLE.get(file, ())):
        return "a non-number for a number key"
    return None


def _fuzz_file(file: str, data: st.DataObject) -> None:
    path_in_config = REPO / "config" / file
    document = yaml.safe_load(path_in_config.read_text())
    leaves = _leaves(document)
    key, old = data.draw(st.sampled_from(leaves), label="key")
    new = data.draw(ADVERSARIAL, label="value")
    directory = _shared_copy()
    changed = yaml.safe_load(path_in_config.read_text())
    P.set_key(changed, key, new)
    target = directory / file
    original = target.read_text()
    target.write_text(yaml.safe_dump(changed, sort_keys=False))
    saved = os.environ.get("VTDP_CONFIG_DIR")
    os.environ["VTDP_CONFIG_DIR"] = str(directory)
    try:
        _loaders()[file](directory)
    except (ConfigError, ValueError) as error:
        message = str(error)
        assert Path(file).name in message or "skill" in message, f"{key}={new!r}: error names no file: {message}"
        return
    finally:
        target.write_text(original)
        if saved is None:
            os.environ.pop("VTDP_CONFIG_DIR", None)
        else:
            os.environ["VTDP_CONFIG_DIR"] = saved
    reason = _must_refuse(file, key, old, new)
    assert reason is None, f"{file}: {key}: {new!r} ({reason}) was accepted"


_COPY: list[Any] = []


def _shared_copy() -> Path:
    """One copy of config/ for the whole module (each example rewrites one file and restores it)."""
    if not _COPY:
        tmp = tempfile.TemporaryDirectory(prefix="vtdp-fuzz-")
        shutil.copytree(REPO / "config", Path(tmp.name) / "config", ignore=shutil.ignore_patterns("policy"))
        _COPY.append(tmp)
    return Path(_COPY[0].name) / "config"


@pytest.mark.parametrize("file", sorted(LOOSE))
@CONFIG_FUZZ
@given(data=st.data())
def test_config_values(file: str, data: st.DataObject) -> None:
    _fuzz_file(file, data)


@FUZZ
@given(text=st.text(max_size=200))
def test_config_text_never_crashes(text: str) -> None:
    """Arbitrary text as a config file: a mapping or a ConfigError naming the file (with a line if YAML)."""
    from sim_bridge.validation import parse_yaml_text

    try:
        data = parse_yaml_text(text, "fuzz.yaml")
    except ConfigError as error:
        assert str(error).startswith("fuzz.yaml")
        return
    assert isinstance(data, dict) and not _non_finite(data)


# ---- CLI arguments ---------------------------------------------------------------------------------------
NUMERIC_OPTIONS = [
    (["skills", "eval", "--skill", "grasp", "--episodes"], "episodes", lambda v: isinstance(v, int) and v >= 1),
    (["datagen", "--task", "OS", "--episodes"], "episodes", lambda v: isinstance(v, int) and v >= 1),
    (["datagen", "--task", "OS", "--seed"], "seed", lambda v: isinstance(v, int) and 0 <= v < 2**32),
    (["vask", "run", "--task", "OS", "--episodes"], "episodes", lambda v: isinstance(v, int) and v >= 1),
    (["tasks", "render", "--task", "OS", "--out", "/tmp/x.png", "--width"], "width",
     lambda v: isinstance(v, int) and v >= 1),
    (["bench", "graph", "--duration-s"], "duration_s", lambda v: isinstance(v, float) and math.isfinite(v) and v > 0),
    (["bench", "sim", "--frames"], "frames", lambda v: isinstance(v, int) and v >= 1),
]
ARG_TEXT = st.one_of(st.sampled_from(["0", "-1", "1", "nan", "inf", "-inf", "1e3", "0x10", "4294967296", " 3",
                                      "1_000", "", "--", "\0"]),
                     st.integers(-(2**33), 2**33).map(str), st.floats().map(str), st.text(max_size=8))


def _parse(argv: list[str]) -> argparse.Namespace | None:
    from vtdp_ros.cli import build_parser

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            return build_parser().parse_args(argv)
        except SystemExit as exit_:
            assert exit_.code == 2
            lines = err.getvalue().strip().splitlines()
            assert len(lines) == 1 and ": error: " in lines[0], err.getvalue()
            return None


@pytest.mark.parametrize("prefix, dest, valid", NUMERIC_OPTIONS, ids=[" ".join(o[0][:2]) + " " + o[0][-1]
                                                                       for o in NUMERIC_OPTIONS])
@FUZZ
@given(text=ARG_TEXT)
def test_numeric_arguments(prefix: list[str], dest: str, valid: Any, text: str) -> None:
    args = _parse([*prefix, text])
    if args is not None:
        assert valid(getattr(args, dest)), f"{prefix[-1]} {text!r} accepted as {getattr(args, dest)!r}"


PATH_TEXT = st.one_of(st.sampled_from(["", ".", "/", "/sys/x", "/proc/1/x", "/dev/null", "/etc/passwd",
                                       "/etc/passwd/x", "a\0b", "~", "/tmp", "x" * 300, "/tmp/" + "y/" * 50]),
                      st.text(max_size=12))


@pytest.mark.parametrize("option, kind", [("--out", "dir"), ("--episodes-out", "file")])
@FUZZ
@given(text=PATH_TEXT)
def test_output_path_arguments(option: str, kind: str, text: str) -> None:
    argv = (["datagen", "--task", "OS", "--out", text] if option == "--out"
            else ["vask", "run", "--task", "OS", "--episodes-out", text])
    args = _parse(argv)
    if args is None:
        return
    path = args.out if option == "--out" else args.episodes_out
    if kind == "dir":
        assert not path.exists() or path.is_dir(), f"--out {text!r} accepted but is not a directory"
    else:
        assert not path.is_dir(), f"--episodes-out {text!r} accepted but is a directory"


# ---- messages --------------------------------------------------------------------------------------------
JSON_SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-(2**70), 2**70), st.floats(allow_nan=False),
                         st.text(max_size=8))
JSON_VALUES = st.recursive(JSON_SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                                 st.dictionaries(st.text(max_size=6), inner,
                                                                                 max_size=3)), max_leaves=12)
VALID = {
    "skill_plan": {"kind": "skill_plan", "version": 1, "plan_id": "p", "instruction": "stack",
                   "steps": [{"skill": "grasp", "params": {"target_object": "block"}, "description": ""}],
                   "task": "OS"},
    "skill_status": {"kind": "skill_status", "version": 1, "plan_id": "p", "step_index": 0, "skill": "grasp",
                     "state": "running", "message": ""},
    "episode_event": {"kind": "episode_event", "version": 1, "event": "start", "episode_id": "e", "task": "OS",
                      "seed": 3, "success": False, "info": {}},
    "task_request": {"kind": "task_request", "version": 1, "task": "OS", "seed": 0, "instruction": "",
                     "request_id": ""},
}


def _decode_ok_or_format_error(text: str) -> Any:
    from msgs_py import semantic
    from msgs_py.errors import MessageFormatError

    try:
        message = semantic.decode(text)
    except MessageFormatError as error:
        assert error.field, error
        return None
    # accepted: it must survive its own round trip (every field typed as declared, all JSON finite)
    again = semantic.decode(semantic.encode(message))
    assert again == message
    return message


@FUZZ
@given(text=st.one_of(st.text(max_size=60), JSON_VALUES.map(json.dumps)))
def test_semantic_decode_arbitrary_text(text: str) -> None:
    _decode_ok_or_format_error(text)


@FUZZ
@given(kind=st.sampled_from(sorted(VALID)), data=st.data())
def test_semantic_decode_mutated_messages(kind: str, data: st.DataObject) -> None:
    """One field of a valid message replaced (or removed, or an extra one added)."""
    message = json.loads(json.dumps(VALID[kind]))
    key = data.draw(st.sampled_from([*message, "extra_field"]), label="key")
    action = data.draw(st.sampled_from(["replace", "delete"]), label="action")
    if action == "delete" and key in message:
        del message[key]
    else:
        message[key] = data.draw(st.one_of(JSON_VALUES, st.sampled_from([math.nan, math.inf])), label="value")
    text = json.dumps(message)  # NaN/inf become the non-JSON tokens NaN/Infinity: must be refused
    decoded = _decode_ok_or_format_error(text)
    if decoded is not None:
        assert "NaN" not in text and "Infinity" not in text, f"{key}={message.get(key)!r} accepted"


UINT32 = st.integers(0, 2**32 - 1)


@FUZZ
@given(height=st.integers(0, 4), width=st.integers(0, 6), point_step=st.sampled_from([0, 1, 4, 12, 16, 2**31]),
       row_extra=st.integers(-20, 20), data_extra=st.integers(-40, 40), bigendian=st.booleans(),
       is_dense=st.booleans(), offsets=st.lists(st.integers(0, 24), min_size=1, max_size=4),
       datatypes=st.lists(st.integers(0, 9), min_size=1, max_size=4), count=st.integers(0, 3),
       nan_policy=st.sampled_from(["drop", "keep", "reject"]), values=st.floats(width=32))
def test_pointcloud2_decode(height: int, width: int, point_step: int, row_extra: int, data_extra: int,
                            bigendian: bool, is_dense: bool, offsets: list[int], datatypes: list[int], count: int,
                            nan_policy: str, values: float) -> None:
    from sensor_msgs.msg import PointCloud2, PointField

    from msgs_py import pointcloud2
    from msgs_py.errors import MessageFormatError

    names = ["x", "y", "z", "rgb"]
    fields = [PointField(name=names[i], offset=o, datatype=d, count=count)
              for i, (o, d) in enumerate(zip(offsets, datatypes, strict=False))]
    row_step = max(0, min(2**32 - 1, width * point_step + row_extra))
    size = max(0, min(4096, row_step * height + data_extra))
    payload = np.full(size // 4 + 1, values, dtype=np.float32).tobytes()[:size]
    msg = PointCloud2(height=height, width=width, fields=fields, is_bigendian=bigendian, point_step=point_step,
                      row_step=row_step, data=payload, is_dense=is_dense)
    try:
        xyz = pointcloud2.msg_to_xyz(msg, nan_policy=nan_policy)
    except MessageFormatError as error:
        assert error.field
        return
    assert xyz.ndim == 2 and xyz.shape[1] == 3 and xyz.shape[0] <= height * width
    if nan_policy != "keep":
        assert np.isfinite(xyz).all()
