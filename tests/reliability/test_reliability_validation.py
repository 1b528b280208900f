"""The shared validation layer (sim_bridge/validation.py): messages name file, key path and expectation."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sim_bridge import validation as v


def test_yaml_syntax_error_names_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "graph.yaml"
    path.write_text("name: x\ntiming:\n  a: 1\n   b: 2\n")
    with pytest.raises(v.ConfigError, match=r"^graph\.yaml:4: not valid YAML: "):
        v.load_yaml_file(path)


def test_non_finite_numbers_are_refused_anywhere(tmp_path: Path) -> None:
    path = tmp_path / "safety.yaml"
    path.write_text("command:\n  limits: [0.1, .inf]\n")
    with pytest.raises(v.ConfigError, match=r"safety\.yaml: command\.limits\[1\]: expected a finite number, got inf"):
        v.load_yaml_file(path)


@pytest.mark.parametrize("text, problem", [("", "top level must be a mapping, got null"),
                                           ("- 1\n", "top level must be a mapping"),
                                           ("{1: a}\n", "key 1 must be a string")])
def test_document_shape(text: str, problem: str) -> None:
    with pytest.raises(v.ConfigError, match=problem):
        v.parse_yaml_text(text, "x.yaml")


def test_missing_and_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(v.ConfigError, match="x.yaml: config file not found"):
        v.load_yaml_file(tmp_path / "x.yaml")
    with pytest.raises(v.ConfigError, match="not a file"):
        v.load_yaml_file(tmp_path)
    binary = tmp_path / "b.yaml"
    binary.write_bytes(b"a: \xff\xfe\n")
    with pytest.raises(v.ConfigError, match="b.yaml: not UTF-8"):
        v.load_yaml_file(binary)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, 0, -1, True, "0.2", None, [0.2], 10**400])
def test_positive_number_refuses(value: object) -> None:
    with pytest.raises(v.ConfigError, match=r"^safety\.yaml: command\.max_linear_speed_m_s: expected a finite "
                                            r"number > 0, got "):
        v.number(value, "safety.yaml: command.max_linear_speed_m_s", gt=0)


def test_number_bounds_and_null() -> None:
    assert v.number(3, "k", gt=0) == 3.0 and isinstance(v.number(3, "k"), float)
    assert v.number(None, "k", gt=0, allow_none=True) is None
    assert v.number(0, "k", ge=0) == 0.0
    with pytest.raises(v.ConfigError, match="<= 2"):
        v.number(2.5, "k", ge=0, le=2)
    assert v.integer(4, "k", gt=0) == 4
    with pytest.raises(v.ConfigError, match="expected an integer > 0, got 2.5"):
        v.integer(2.5, "k", gt=0)


@pytest.mark.parametrize("value", ["false", "true", 0, 1, None, "no"])
def test_booleans_only_from_yaml_booleans(value: object) -> None:
    with pytest.raises(v.ConfigError, match="executor.yaml: policies.force_penalty: expected true or false"):
        v.boolean(value, "executor.yaml: policies.force_penalty")
    assert v.boolean(False, "k") is False


def test_key_paths_and_unknown_keys() -> None:
    assert v.join("safety.yaml", "command") == "safety.yaml: command"
    assert v.join("safety.yaml: command", "x") == "safety.yaml: command.x"
    with pytest.raises(v.ConfigError, match="datagen.yaml: filter.max_mean_force_n: unknown key"):
        v.check_keys({"max_mean_force_n": 1}, ["max_mean_contact_force_n"], "datagen.yaml: filter")
    with pytest.raises(v.ConfigError, match="safety.yaml: contact.max_pad_normal_force_n: missing key"):
        v.require_key({}, "max_pad_normal_force_n", "safety.yaml: contact")


def test_check_value_follows_annotations() -> None:
    assert v.check_value(list[float], [1, 2.5], "k") == [1.0, 2.5]
    assert v.check_value(float | None, None, "k") is None
    with pytest.raises(v.ConfigError, match=r"k\[1\]: expected a finite number"):
        v.check_value(list[float], [1, "x"], "k")
    with pytest.raises(v.ConfigError, match="k: expected an integer"):
        v.check_value(int, True, "k")
    with pytest.raises(v.ConfigError, match="or null"):
        v.check_value(float | None, "x", "k")
