"""The VASK knowledge base: config/vask.yaml (typed, validated), the system prompt and the chat messages.

The system prompt is operational context + the skill library (config/skills.yaml) + the role, guidelines
and answer format; the user message carries the instruction and the scene's RGB image as a PNG data URL
(the OpenAI vision message format), so any OpenAI-compatible VLM endpoint can read it.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from sim_bridge.config import ConfigError, config_dir, load_yaml
from vtdp_ros.skills.library import GRIPPER_STATES, SkillEntry

# The line the user message starts the instruction with; the loopback stand-in looks for it too.
INSTRUCTION_PREFIX = "Instruction: "


@dataclasses.dataclass(frozen=True)
class VLMEndpoint:
    """Where and how to call the VLM; the API key itself lives in the environment (``api_key_env``)."""

    base_url: str
    model: str
    api_key_env: str
    timeout_s: float
    max_plan_attempts: int
    temperature: float
    max_tokens: int

    def api_key(self) -> str | None:
        """The key from the environment, or None when the variable is unset or empty (no auth header)."""
        return os.environ.get(self.api_key_env) or None


@dataclasses.dataclass(frozen=True)
class SystemPrompt:
    role: str
    guidelines: list[str]
    answer_format: str


@dataclasses.dataclass(frozen=True)
class VASKConfig:
    operational_context: str
    system_prompt: SystemPrompt
    scene_objects: dict[str, dict[str, str]]  # task -> object name -> what the VLM should know about it
    vlm: VLMEndpoint

    def objects_for(self, task: str) -> dict[str, str] | None:
        """The scene objects of ``task``; None for no task or a task without a list (no name check)."""
        return self.scene_objects.get(task) if task else None


def load_vask_config(path: Path | None = None) -> VASKConfig:
    """Load config/vask.yaml; a missing or malformed key raises ConfigError naming it."""
    path = path or config_dir() / "vask.yaml"
    data = load_yaml(path)
    where = path.name
    _check_keys(data, {"version", "operational_context", "system_prompt", "scene_objects", "vlm"}, where)
    if data.get("version") != 1:
        raise ConfigError(f"{where}: version: expected 1, got {data.get('version')!r}")
    prompt = _mapping(data, "system_prompt", where)
    _check_keys(prompt, {"role", "guidelines", "answer_format"}, f"{where}: system_prompt")
    guidelines = prompt.get("guidelines", [])
    if not isinstance(guidelines, list) or not all(isinstance(g, str) and g.strip() for g in guidelines):
        raise ConfigError(f"{where}: system_prompt.guidelines: must be a list of non-empty strings")
    return VASKConfig(
        operational_context=_text(data, "operational_context", where),
        system_prompt=SystemPrompt(role=_text(prompt, "role", f"{where}: system_prompt"), guidelines=guidelines,
                                   answer_format=_text(prompt, "answer_format", f"{where}: system_prompt")),
        scene_objects=_scene_objects(_mapping(data, "scene_objects", where), f"{where}: scene_objects"),
        vlm=parse_endpoint(_mapping(data, "vlm", where), f"{where}: vlm"),
    )


def _check_keys(data: Mapping[str, Any], allowed: set[str], where: str) -> None:
    if "api_key" in data:
        # A key in a checked-in file leaks; the file names the variable that holds it instead.
        raise ConfigError(f"{where}.api_key: do not put the API key in the file; set the environment variable "
                          "named by vlm.api_key_env")
    unknown = set(data) - allowed
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)}")


def _mapping(data: Mapping[str, Any], key: str, where: str) -> dict[str, Any]:
    value = data.get(key)
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: {key}: missing or not a mapping")
    return value


def _text(data: Mapping[str, Any], key: str, where: str) -> str:
    value = data.get(key)
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(f"{where}: {key}: missing or not a non-empty string")
    return value.strip()


def _scene_objects(data: dict[str, Any], where: str) -> dict[str, dict[str, str]]:
    result = {}
    for task, objects in data.items():
        if not isinstance(objects, dict) or not objects:
            raise ConfigError(f"{where}.{task}: must be a non-empty mapping of object name -> description")
        for name, text in objects.items():
            if not isinstance(name, str) or not re.fullmatch(r"[a-z][a-z0-9_]*", name):
                raise ConfigError(f"{where}.{task}: object name {name!r} must be snake_case")
            if not isinstance(text, str) or not text.strip():
                raise ConfigError(f"{where}.{task}.{name}: description must be a non-empty string")
        result[str(task)] = dict(objects)
    return result


def parse_endpoint(data: Mapping[str, Any], where: str) -> VLMEndpoint:
    """The ``vlm`` endpoint from a mapping (the file's section, or it with overrides); ConfigError naming the key."""
    fields = {f.name for f in dataclasses.fields(VLMEndpoint)}
    _check_keys(data, fields, where)
    missing = fields - set(data)
    if missing:
        raise ConfigError(f"{where}: missing key(s) {sorted(missing)}")
    if not re.fullmatch(r"https?://\S+", str(data["base_url"])):
        raise ConfigError(f"{where}.base_url: expected an http:// or https:// URL, got {data['base_url']!r}")
    for key in ("model", "api_key_env"):
        if not isinstance(data[key], str) or not data[key].strip():
            raise ConfigError(f"{where}.{key}: must be a non-empty string")
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", data["api_key_env"]):
        raise ConfigError(f"{where}.api_key_env: {data['api_key_env']!r} is not an environment variable name")
    for key, integer in (("timeout_s", False), ("max_plan_attempts", True), ("max_tokens", True)):
        if not _is_number(data[key], integer) or data[key] <= 0:
            raise ConfigError(f"{where}.{key}: expected a positive {'integer' if integer else 'number'}, "
                              f"got {data[key]!r}")
    if not _is_number(data["temperature"], False) or not 0.0 <= data["temperature"] <= 2.0:
        raise ConfigError(f"{where}.temperature: expected a number in [0, 2], got {data['temperature']!r}")
    return VLMEndpoint(base_url=data["base_url"].rstrip("/"), model=data["model"], api_key_env=data["api_key_env"],
                       timeout_s=float(data["timeout_s"]), max_plan_attempts=int(data["max_plan_attempts"]),
                       temperature=float(data["temperature"]), max_tokens=int(data["max_tokens"]))


def _is_number(value: Any, integer: bool) -> bool:
    if isinstance(value, bool):
        return False
    return isinstance(value, int) if integer else isinstance(value, (int, float))


# ---- prompt -------------------------------------------------------------------------------------------------


def describe_skill(skill: SkillEntry) -> str:
    """One skill as the VLM reads it: what it does, its contact forces, parameters and gripper states."""
    forces = ", ".join(skill.contact_forces) if skill.contact_forces else "none (no contact)"
    lines = [f"### {skill.name} (id: {skill.id})", f"Description: {skill.description.strip()}",
             f"Contact forces: {forces}", "Parameters:"]
    if not skill.parameters:
        lines.append("  (none)")
    for name, schema in skill.parameters.items():
        lines.append(f"  - {name}: {_describe_parameter(name, schema, skill)}")
    if skill.required_one_of:
        alternatives = " or ".join("+".join(group) for group in skill.required_one_of)
        lines.append(f"  (give at least one of: {alternatives})")
    before = " or ".join(skill.gripper_before)
    after = skill.gripper_after or "unchanged"
    lines += [f"Gripper state: before {before}; after {after}",
              f"Preconditions: {'; '.join(skill.preconditions)}",
              f"Postconditions: {'; '.join(skill.postconditions)}"]
    return "\n".join(lines)


def _describe_parameter(name: str, schema: Mapping[str, Any], skill: SkillEntry) -> str:
    kind = schema.get("type", "any")
    if kind == "array":
        kind = f"array of {schema.get('length', '')} {schema.get('items', 'value')}s".replace("  ", " ")
    parts = [kind]
    if "minimum" in schema or "maximum" in schema:
        parts.append(f"range [{schema.get('minimum', '-inf')}, {schema.get('maximum', 'inf')}]")
    if "default" in schema:
        parts.append(f"default {json.dumps(schema['default'])}")
    if name in skill.required:
        parts.append("required")
    text = ", ".join(parts)
    return f"{text}; {schema['description']}" if schema.get("description") else text


def build_system_prompt(config: VASKConfig, library: Mapping[str, SkillEntry], task: str = "") -> str:
    """The whole knowledge base as one system message."""
    prompt = config.system_prompt
    sections = [prompt.role.strip(),
                "## Operational context\n" + config.operational_context.strip(),
                "## Gripper states\n" + "\n".join(f"- {state}: {text}" for state, text in GRIPPER_STATES.items()),
                "## Atomic skill library\n" + "\n\n".join(describe_skill(skill) for skill in library.values())]
    objects = config.objects_for(task)
    if objects:
        sections.append(f"## Scene objects of task {task}\n"
                        + "\n".join(f"- {name}: {text}" for name, text in objects.items()))
    if prompt.guidelines:
        sections.append("## Guidelines\n" + "\n".join(f"- {line}" for line in prompt.guidelines))
    sections.append("## Answer format\n" + prompt.answer_format.strip())
    return "\n\n".join(sections)


def encode_png_data_url(rgb: np.ndarray) -> str:
    """An RGB uint8 HxWx3 image as a ``data:image/png;base64,...`` URL (lossless, so the VLM sees our pixels)."""
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an RGB uint8 HxWx3 array, got {getattr(rgb, 'dtype', type(rgb))} "
                         f"{getattr(rgb, 'shape', '')}")
    ok, png = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))  # cv2 is BGR
    if not ok:
        raise ValueError("cv2 could not encode the image as PNG")
    return "data:image/png;base64," + base64.b64encode(png.tobytes()).decode("ascii")


def build_messages(config: VASKConfig, library: Mapping[str, SkillEntry], instruction: str, rgb: np.ndarray,
                   task: str = "") -> list[dict[str, Any]]:
    """OpenAI chat-completions ``messages``: the system prompt, then the instruction with the image."""
    if not instruction.strip():
        raise ValueError("the instruction is empty")
    text = f"{INSTRUCTION_PREFIX}{instruction.strip()}\n"
    if task:
        text += f"Task: {task}\n"
    text += "The image shows the current scene from the D415 camera. Plan the skill sequence."
    return [{"role": "system", "content": build_system_prompt(config, library, task)},
            {"role": "user", "content": [{"type": "text", "text": text},
                                         {"type": "image_url", "image_url": {"url": encode_png_data_url(rgb)}}]}]
