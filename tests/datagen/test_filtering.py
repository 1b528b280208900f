"""The paper's demo filter (success + low contact force) and the manifest, on synthetic episode figures."""

from __future__ import annotations

import json

import pytest

from vtdp_ros.datagen import filtering as F
from vtdp_ros.datagen.recording import DatagenConfigError, load_datagen_config


@pytest.mark.parametrize(("success", "mean", "peak", "error", "planned", "expected"), [
    (True, 3.0, 6.0, None, True, None),
    (True, 5.0, 10.0, None, True, None),                 # thresholds are inclusive
    (False, 3.0, 6.0, None, True, F.TASK_FAILED),
    (True, 5.1, 6.0, None, True, F.MEAN_FORCE),
    (True, 3.0, 10.5, None, True, F.PEAK_FORCE),
    (True, 8.4, 20.0, None, True, F.MEAN_FORCE),         # mean checked before peak
    (False, 8.4, 20.0, None, True, F.TASK_FAILED),       # success checked before force
    (True, None, None, None, True, F.NO_CONTACT),
    (True, 3.0, 6.0, "RuntimeError: x", True, F.EXECUTION_ERROR),
    (False, None, None, None, False, F.PLAN_FAILED),
])
def test_judge(success, mean, peak, error, planned, expected):
    assert F.judge(success, mean, peak, 5.0, 10.0, error, planned) == expected


def _entry(eid: str, kept: bool, reason: str | None, bag: str | None = None) -> F.ManifestEntry:
    return F.ManifestEntry(eid, "OS", 0, bag or eid, kept, reason, kept, 100, 100, 3.123456, 6.0, ["grasp"])


def test_manifest_written_atomically_and_merged(tmp_path):
    manifest = F.Manifest(tmp_path, {"max_mean_contact_force_n": 5.0})
    manifest.add(_entry("a", True, None))
    manifest.add(_entry("b", False, F.TASK_FAILED, "rejected/b"))
    data = json.loads((tmp_path / F.MANIFEST).read_text())
    assert [e["episode_id"] for e in data["episodes"]] == ["a", "b"]
    keys = {"episode_id", "task", "seed", "bag", "kept", "reject_reason", "task_success", "path_length_steps",
            "mean_contact_force_n", "peak_contact_force_n", "plan_skills"}
    assert keys <= set(data["episodes"][0])
    assert data["episodes"][0]["mean_contact_force_n"] == 3.1235
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob(".*.tmp"))
    again = F.Manifest(tmp_path, {})  # a later run appends to the same folder's manifest
    again.add(_entry("c", True, None))
    assert [e["episode_id"] for e in json.loads((tmp_path / F.MANIFEST).read_text())["episodes"]] == ["a", "b", "c"]


def test_place_bag(tmp_path):
    for name in ("kept", "bad"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metadata.yaml").write_text("x")
    assert F.place_bag(tmp_path, tmp_path / "kept", True) == tmp_path / "kept"
    moved = F.place_bag(tmp_path, tmp_path / "bad", False)
    assert moved == tmp_path / F.REJECTED_DIR / "bad" and (moved / "metadata.yaml").is_file()
    assert not (tmp_path / "bad").exists()


def test_config_defaults_and_checks(tmp_path):
    config = load_datagen_config()
    assert config.max_mean_contact_force_n == 5.0 and config.max_peak_contact_force_n == 10.0
    assert config.merger.n_visual == 256 and config.merger.n_tactile == 128
    bad = tmp_path / "datagen.yaml"
    bad.write_text("out_root: x\nfilter: {max_mean_contact_force_n: 5}\nrecording: {}\n")
    with pytest.raises(DatagenConfigError, match="missing key"):
        load_datagen_config(bad)
