"""Task configs: all four load; an unknown task or a malformed config fails naming the field."""

import copy

import pytest
import yaml

from sim_bridge.config import ConfigError, config_dir
from sim_bridge.tasks import TASK_NAMES, config_from_dict, load_task_config, make_task
from sim_bridge.tasks.config import Range


def raw(name: str) -> dict:
    return yaml.safe_load((config_dir() / "tasks" / f"{name}.yaml").read_text())


@pytest.mark.parametrize("name", TASK_NAMES)
def test_each_task_config_loads_with_instruction_and_ranges(name):
    config = load_task_config(name)
    assert config.name == name
    assert config.instruction.strip()
    assert config.max_steps > 0
    placements = [getattr(config, part).placement for part in ("block", "platform", "box", "object", "cabinet",
                                                                "cup", "bowl") if hasattr(config, part)]
    assert len(placements) == 2
    assert all(isinstance(p.x_m, Range) and p.x_m.low <= p.x_m.high for p in placements)


def test_cp_instruction_is_the_papers():
    assert load_task_config("CP").instruction == "Open the drawer and place the object inside"


def test_unknown_task_name_is_named():
    with pytest.raises(ConfigError, match=r"task: unknown task name 'XX'.*OS, OP, CP, PB"):
        load_task_config("XX")


def test_unknown_task_name_in_make_task():
    with pytest.raises(ConfigError, match="unknown task name 'stack'"):
        make_task("stack", world=None)


@pytest.mark.parametrize("edit, path, fragment", [
    (lambda d: d["block"].pop("mass_kg"), r"OS\.yaml\.block\.mass_kg", "missing required field"),
    (lambda d: d["block"].__setitem__("mass_kg", [0.2, 0.1]), r"OS\.yaml\.block\.mass_kg", "low 0.2 > high 0.1"),
    (lambda d: d["block"].__setitem__("friction", "high"), r"OS\.yaml\.block\.friction", "range"),
    (lambda d: d["block"]["placement"].__setitem__("x_m", [0.4]), r"OS\.yaml\.block\.placement\.x_m", "two numbers"),
    (lambda d: d["success"].__setitem__("lift_height_m", "2cm"), r"OS\.yaml\.success\.lift_height_m", "number"),
    (lambda d: d.__setitem__("max_steps", 2.5), r"OS\.yaml\.max_steps", "integer"),
    (lambda d: d["platform"].__setitem__("colour", "red"), r"OS\.yaml\.platform\.colour", "unknown field"),
    (lambda d: d["block"].__setitem__("size_m", [0.05, 0.05]), r"OS\.yaml\.block\.size_m", "3 positive"),
    (lambda d: d.__setitem__("block", 3), r"OS\.yaml\.block", "expected a mapping"),
])
def test_malformed_os_config_names_the_field(edit, path, fragment):
    data = copy.deepcopy(raw("OS"))
    edit(data)
    with pytest.raises(ConfigError, match=path) as error:
        config_from_dict("OS", data)
    assert fragment in str(error.value)


def test_malformed_geometry_key_names_full_path():
    data = copy.deepcopy(raw("CP"))
    data["cabinet"]["geometry"]["travel"] = 0.2   # the spec field is travel_m
    with pytest.raises(ConfigError, match=r"CP\.yaml\.cabinet\.geometry\.travel: unknown field"):
        config_from_dict("CP", data)


def test_malformed_file_on_disk_names_the_file_and_field(tmp_path):
    data = raw("PB")
    data["cup"]["ball_mass_kg"] = [0.01, "x"]
    (tmp_path / "PB.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"PB\.yaml\.cup\.ball_mass_kg"):
        load_task_config("PB", directory=tmp_path)


def test_name_field_must_match_the_file(tmp_path):
    data = raw("OP")
    data["name"] = "CP"
    (tmp_path / "OP.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"OP\.yaml\.name"):
        load_task_config("OP", directory=tmp_path)


def test_invalid_yaml_is_reported(tmp_path):
    (tmp_path / "OS.yaml").write_text("block: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_task_config("OS", directory=tmp_path)
