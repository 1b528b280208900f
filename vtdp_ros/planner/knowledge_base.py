"""The VASK knowledge base: config/vask.yaml (typed, validated), the system prompt and the chat messages.

The system prompt is operational context + the skill library (config/skills.yaml) + the role, guidelines
and answer format; the user message carries the instruction and the scene's RGB image as a PNG data URL
(the OpenAI vision message format), so any OpenAI-compatible VLM endpoint can read it.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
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
TASK_PREFIX = "Task: "  # the offline planners read the task (its scene objects) from this line
RESPONSE_FORMATS = ("auto", "json_schema", "json_object", "none")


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
    # Infrastructure retries (429 / 5xx / timeouts), apart from the plan-correction attempts above.
    max_retries: int = 4
    retry_backoff_s: float = 1.0        # first wait; doubles per retry unless the server sends Retry-After
    retry_budget_s: float = 60.0        # total seconds of waiting over one completion's retries
    response_format: str = "auto"       # auto | json_schema | json_object | none (auto: schema, fall back on 400)

    @property
    def configured(self) -> bool:
        """Whether an endpoint is set (the shipped config has none: the default planner is offline)."""
        return bool(self.base_url and self.model)

    def api_key(self) -> str | None:
        """The key from the environment, or None when the variable is unset or empty (no auth header)."""
        return os.environ.get(self.api_key_env) or None


@dataclasses.dataclass(frozen=True)
class SystemPrompt:
    role: str
    guidelines: list[str]
    answer_format: str


# Planner backends: grounded (offline, embeddings + search), smollm2 (offline local LLM, constrained decoding),
# keyword (the loopback rule-table test fixture), endpoint (an OpenAI-compatible VLM).
PLANNERS = ("grounded", "smollm2", "keyword", "endpoint")


@dataclasses.dataclass(frozen=True)
class PlanLimits:
    """Bounds every plan is checked against, whoever wrote it (plan_validation.parse_plan)."""

    max_steps: int = 12
    max_text_chars: int = 4000          # the whole answer and the instruction
    workspace_min_m: tuple[float, float, float] = (0.25, -0.30, 0.0)
    workspace_max_m: tuple[float, float, float] = (0.75, 0.30, 0.45)


@dataclasses.dataclass(frozen=True)
class VASKConfig:
    operational_context: str
    system_prompt: SystemPrompt
    scene_objects: dict[str, dict[str, str]]  # task -> object name -> what the VLM should know about it
    vlm: VLMEndpoint
    planner: str = "grounded"  # the default backend: one of PLANNERS
    limits: PlanLimits = dataclasses.field(default_factory=lambda: PlanLimits())

    def objects_for(self, task: str) -> dict[str, str] | None:
        """The scene objects of ``task``; None for no task or a task without a list (no name check)."""
        return self.scene_objects.get(task) if task else None


def load_vask_config(path: Path | None = None) -> VASKConfig:
    """Load config/vask.yaml; a missing or malformed key raises ConfigError naming it."""
    path = path or config_dir() / "vask.yaml"
    data = load_yaml(path)
    where = path.name
    _check_keys(data, {"version", "operational_context", "system_prompt", "scene_objects", "vlm", "planner",
                       "limits", "waypoints"}, where)  # waypoints: vtdp_ros/planner/waypoints.py loads it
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
        planner=parse_planner_name(data.get("planner", "grounded"), f"{where}: planner"),
        limits=_limits(data.get("limits", {}), f"{where}: limits"),
    )


def parse_planner_name(value: Any, where: str = "planner") -> str:
    """One of PLANNERS ("loopback" is read as its synonym "keyword"); ConfigError otherwise."""
    name = "keyword" if value == "loopback" else value
    if name not in PLANNERS:
        raise ConfigError(f"{where}: expected one of {', '.join(PLANNERS)}, got {value!r}")
    return name


def _limits(data: Any, where: str) -> PlanLimits:
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: must be a mapping")
    _check_keys(data, {"max_steps", "max_text_chars", "workspace_m"}, where)
    values: dict[str, Any] = {}
    for key in ("max_steps", "max_text_chars"):
        if key in data:
            if not _is_number(data[key], True) or data[key] < 1:
                raise ConfigError(f"{where}.{key}: expected a positive integer, got {data[key]!r}")
            values[key] = int(data[key])
    if "workspace_m" in data:
        box = data["workspace_m"]
        if not isinstance(box, dict) or set(box) != {"min", "max"}:
            raise ConfigError(f"{where}.workspace_m: expected a mapping with min and max")
        corners = []
        for key in ("min", "max"):
            corner = box[key]
            if (not isinstance(corner, list) or len(corner) != 3
                    or not all(_is_number(v, False) and math.isfinite(v) for v in corner)):
                raise ConfigError(f"{where}.workspace_m.{key}: expected 3 finite numbers [x, y, z], got {corner!r}")
            corners.append(tuple(float(v) for v in corner))
        if not all(low < high for low, high in zip(*corners, strict=True)):
            raise ConfigError(f"{where}.workspace_m: min must be below max on every axis, got {box!r}")
        values["workspace_min_m"], values["workspace_max_m"] = corners
    return PlanLimits(**values)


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
    optional = {f.name for f in dataclasses.fields(VLMEndpoint) if f.default is not dataclasses.MISSING}
    _check_keys(data, fields, where)
    missing = fields - optional - set(data)
    if missing:
        raise ConfigError(f"{where}: missing key(s) {sorted(missing)}")
    # null base_url/model: no endpoint configured (the offline planners need none; `endpoint` then asks for one).
    base_url = "" if data["base_url"] is None else data["base_url"]
    model = "" if data["model"] is None else data["model"]
    if not isinstance(base_url, str) or (base_url and not re.fullmatch(r"https?://\S+", base_url)):
        raise ConfigError(f"{where}.base_url: expected an http:// or https:// URL or null, got {base_url!r}")
    if bool(base_url) != bool(model):
        raise ConfigError(f"{where}: base_url and model go together (both set or both null), got "
                          f"base_url {base_url or None!r}, model {model or None!r}")
    if model != "" and (not isinstance(model, str) or not model.strip()):
        raise ConfigError(f"{where}.model: must be a non-empty string or null")
    if not isinstance(data["api_key_env"], str) or not data["api_key_env"].strip():
        raise ConfigError(f"{where}.api_key_env: must be a non-empty string")
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", data["api_key_env"]):
        raise ConfigError(f"{where}.api_key_env: {data['api_key_env']!r} is not an environment variable name")
    for key, integer in (("timeout_s", False), ("max_plan_attempts", True), ("max_tokens", True)):
        if not _is_number(data[key], integer) or data[key] <= 0:
            raise ConfigError(f"{where}.{key}: expected a positive {'integer' if integer else 'number'}, "
                              f"got {data[key]!r}")
    if not _is_number(data["temperature"], False) or not 0.0 <= data["temperature"] <= 2.0:
        raise ConfigError(f"{where}.temperature: expected a number in [0, 2], got {data['temperature']!r}")
    retry = {key: data.get(key, getattr(VLMEndpoint, key)) for key in optional}
    if not _is_number(retry["max_retries"], True) or retry["max_retries"] < 0:
        raise ConfigError(f"{where}.max_retries: expected an integer >= 0, got {retry['max_retries']!r}")
    for key in ("retry_backoff_s", "retry_budget_s"):
        if not _is_number(retry[key], False) or not math.isfinite(retry[key]) or retry[key] < 0:
            raise ConfigError(f"{where}.{key}: expected a number >= 0, got {retry[key]!r}")
    if retry["response_format"] not in RESPONSE_FORMATS:
        raise ConfigError(f"{where}.response_format: expected one of {', '.join(RESPONSE_FORMATS)}, "
                          f"got {retry['response_format']!r}")
    return VLMEndpoint(base_url=base_url.rstrip("/"), model=model, api_key_env=data["api_key_env"],
                       timeout_s=float(data["timeout_s"]), max_plan_attempts=int(data["max_plan_attempts"]),
                       temperature=float(data["temperature"]), max_tokens=int(data["max_tokens"]),
                       max_retries=int(retry["max_retries"]), retry_backoff_s=float(retry["retry_backoff_s"]),
                       retry_budget_s=float(retry["retry_budget_s"]), response_format=retry["response_format"])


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
    # One line: an instruction cannot smuggle its own "Task:" or "Instruction:" line into the message.
    text = f"{INSTRUCTION_PREFIX}{' '.join(instruction.split())}\n"
    if task:
        text += f"{TASK_PREFIX}{task}\n"
    text += "The image shows the current scene from the D415 camera. Plan the skill sequence."
    return [{"role": "system", "content": build_system_prompt(config, library, task)},
            {"role": "user", "content": [{"type": "text", "text": text},
                                         {"type": "image_url", "image_url": {"url": encode_png_data_url(rgb)}}]}]
