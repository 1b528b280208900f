"""VASK knowledge base: config/vask.yaml, the skill library's planning fields, system prompt, messages."""

import base64

import cv2
import numpy as np
import pytest
import yaml

from sim_bridge.config import ConfigError, config_dir, load_yaml
from vtdp_ros.planner.knowledge_base import build_messages, build_system_prompt, load_vask_config
from vtdp_ros.skills.library import load_skill_library

TASKS = ["OS", "OP", "CP", "PB"]


def test_config_loads_offline_by_default_with_no_endpoint(config):
    assert config.planner == "grounded"
    assert config.vlm.base_url == "" and config.vlm.model == "" and not config.vlm.configured
    assert config.vlm.api_key_env == "VTDP_VLM_API_KEY"
    assert config.vlm.timeout_s == 60 and config.vlm.max_plan_attempts == 3 and config.vlm.temperature == 0.0
    assert config.vlm.max_tokens > 0 and config.vlm.max_retries == 4 and config.vlm.response_format == "auto"
    assert config.limits.max_steps == 12 and config.limits.workspace_min_m == (0.25, -0.30, 0.0)
    assert set(config.scene_objects) == set(TASKS)
    assert {"block", "platform"} <= set(config.scene_objects["OS"])
    assert {"lid_handle", "box", "object"} <= set(config.scene_objects["OP"])
    assert {"drawer_handle", "drawer", "object"} <= set(config.scene_objects["CP"])
    assert {"cup", "bowl"} <= set(config.scene_objects["PB"])


def test_every_task_config_has_scene_objects(config):
    for path in sorted((config_dir() / "tasks").glob("*.yaml")):
        name = load_yaml(path)["name"]
        assert config.objects_for(name), f"config/vask.yaml has no scene objects for task {name}"


def test_api_key_comes_from_the_environment(config, monkeypatch):
    monkeypatch.delenv("VTDP_VLM_API_KEY", raising=False)
    assert config.vlm.api_key() is None
    monkeypatch.setenv("VTDP_VLM_API_KEY", "sk-test")
    assert config.vlm.api_key() == "sk-test"


def _write_variant(tmp_path, edit):
    data = yaml.safe_load((config_dir() / "vask.yaml").read_text())
    edit(data)
    path = tmp_path / "vask.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("edit, match", [
    (lambda d: d["vlm"].pop("model"), r"vlm: missing key\(s\) \['model'\]"),
    (lambda d: d["vlm"].update(api_key="sk-secret"), r"vlm\.api_key: do not put the API key in the file"),
    (lambda d: d["vlm"].update(timeout_s=0), r"vlm\.timeout_s: expected a positive number"),
    (lambda d: d["vlm"].update(max_plan_attempts=1.5), r"vlm\.max_plan_attempts: expected a positive integer"),
    (lambda d: d["vlm"].update(temperature=3), r"vlm\.temperature"),
    (lambda d: d["vlm"].update(base_url="127.0.0.1:8000"), r"vlm\.base_url: expected an http"),
    (lambda d: d["vlm"].update(api_key_env="MY KEY"), r"vlm\.api_key_env"),
    (lambda d: d.pop("operational_context"), r"operational_context: missing"),
    (lambda d: d["system_prompt"].pop("answer_format"), r"system_prompt: answer_format: missing"),
    (lambda d: d["scene_objects"].update(OS={"Big Block": "x"}), r"scene_objects\.OS: object name 'Big Block'"),
    (lambda d: d.update(extra=1), r"unknown key\(s\) \['extra'\]"),
    (lambda d: d["vlm"].update(base_url="http://127.0.0.1:8000/v1"), r"vlm: base_url and model go together"),
    (lambda d: d.update(planner="gpt"), r"planner: expected one of grounded, smollm2, keyword, endpoint"),
    (lambda d: d["vlm"].update(max_retries=-1), r"vlm\.max_retries"),
    (lambda d: d["vlm"].update(response_format="xml"), r"vlm\.response_format"),
    (lambda d: d["limits"].update(max_steps=0), r"limits\.max_steps"),
    (lambda d: d["limits"]["workspace_m"].update(min=[0.8, -0.3, 0.0]), r"limits\.workspace_m: min must be below"),
    (lambda d: d["limits"]["workspace_m"].update(max=[0.7, ".nan", 0.4]), r"limits\.workspace_m\.max"),
])
def test_malformed_config_names_the_key(tmp_path, edit, match):
    with pytest.raises(ConfigError, match=match):
        load_vask_config(_write_variant(tmp_path, edit))


def test_skill_library_has_planning_fields(library):
    assert library["open"].gripper_before == ["holding", "clamping"] and library["open"].gripper_after == "empty"
    assert library["grasp"].gripper_before == ["empty"] and library["grasp"].gripper_after == "holding"
    assert library["horizontal_pull"].gripper_after == "clamping"
    for skill in ("rotate", "move", "lateral_move"):
        assert library[skill].gripper_before == ["holding"] and library[skill].gripper_after == "holding"
    assert library["rotate"].required == ["angle_rad"]
    assert set(library["lateral_move"].required) == {"heading_rad", "distance_m"}
    assert library["horizontal_pull"].required == ["opening_m"]
    assert library["grasp"].required == ["target_object"]
    assert library["move"].required_one_of == [["target_position_m"], ["target_object"]]


MINIMAL_SKILL = {"name": "Grasp", "id": "grasp", "learned": True, "description": "d", "contact_forces": ["normal"],
                 "parameters": {"target_object": {"type": "string"}}, "preconditions": ["p"],
                 "postconditions": ["q"]}


def _write_skills(tmp_path, **extra):
    path = tmp_path / "skills.yaml"
    path.write_text(yaml.safe_dump({"version": 1, "skills": [{**MINIMAL_SKILL, **extra}]}))
    return path


def test_a_skill_file_without_planning_fields_still_loads(tmp_path):
    skill = load_skill_library(_write_skills(tmp_path))["grasp"]
    assert skill.gripper_before == ["empty", "holding", "clamping"] and skill.gripper_after is None
    assert skill.required == [] and skill.required_one_of == []


@pytest.mark.parametrize("extra, match", [
    ({"gripper_before": ["flying"]}, r"\(grasp\)\.gripper_before: unknown gripper state 'flying'"),
    ({"gripper_after": "full"}, r"\(grasp\)\.gripper_after: unknown gripper state 'full'"),
    ({"required": ["force_n"]}, r"\(grasp\)\.required: 'force_n' is not a parameter"),
    ({"required_one_of": [["target_object"], ["pose"]]}, r"\(grasp\)\.required_one_of\[1\]: 'pose' is not"),
])
def test_bad_planning_fields_name_skill_and_field(tmp_path, extra, match):
    with pytest.raises(ConfigError, match=match):
        load_skill_library(_write_skills(tmp_path, **extra))


def test_system_prompt_holds_the_whole_knowledge_base(config, library):
    prompt = build_system_prompt(config, library, task="CP")
    assert config.operational_context in prompt
    assert config.system_prompt.role in prompt
    assert config.system_prompt.answer_format in prompt
    assert '"reasoning"' in prompt and '"steps"' in prompt
    for skill in library.values():
        assert f"{skill.name} (id: {skill.id})" in prompt
        assert skill.description.strip() in prompt  # the contact-force description, verbatim
        for force in skill.contact_forces:
            assert force in prompt.split(f"(id: {skill.id})")[1].split("###")[0]
        for name in skill.parameters:
            assert f"- {name}:" in prompt
        for condition in skill.preconditions + skill.postconditions:
            assert condition in prompt
    assert "before empty; after clamping" in prompt  # horizontal_pull's gripper states
    assert "range [-1.8, 1.8], required" in prompt  # rotate's angle schema
    assert "drawer_handle" in prompt and "lid_handle" not in prompt  # only this task's objects


def test_messages_carry_the_instruction_and_a_decodable_png(config, library):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, size=(24, 40, 3), dtype=np.uint8)
    rgb[0, 0] = (255, 0, 0)  # pure red: a swapped channel order would show as blue
    messages = build_messages(config, library, "Open the drawer and place the object inside", rgb, task="CP")
    assert [m["role"] for m in messages] == ["system", "user"]
    assert messages[0]["content"] == build_system_prompt(config, library, "CP")
    text, image = messages[1]["content"]
    assert text["type"] == "text" and "Instruction: Open the drawer and place the object inside" in text["text"]
    assert image["type"] == "image_url"
    prefix = "data:image/png;base64,"
    url = image["image_url"]["url"]
    assert url.startswith(prefix)
    png = base64.b64decode(url[len(prefix):])
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    decoded = cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(decoded, rgb)


@pytest.mark.parametrize("bad", [np.zeros((4, 4), np.uint8), np.zeros((4, 4, 3), np.float32),
                                 np.zeros((4, 4, 4), np.uint8)])
def test_messages_reject_a_non_rgb_image(config, library, bad):
    with pytest.raises(ValueError, match="expected an RGB uint8 HxWx3 array"):
        build_messages(config, library, "stack the block", bad)
