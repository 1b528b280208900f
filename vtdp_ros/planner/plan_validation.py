"""Parse a VLM's answer into a SkillPlan and check it against the skill library.

Every problem is collected (not just the first) so that one correction round can fix them all: JSON
shape, skill names, parameter names/types/ranges, required parameters, scene object names, and the
symbolic feasibility of the sequence (the gripper state simulated from ``empty`` through each skill's
``gripper_before`` / ``gripper_after``).
"""

from __future__ import annotations

import json
import math
import re
import uuid
from collections.abc import Collection, Mapping
from typing import Any

from msgs_py.semantic import SkillPlan, SkillStep
from vtdp_ros.planner.knowledge_base import PlanLimits
from vtdp_ros.skills.library import SkillEntry

START_GRIPPER_STATE = "empty"
_FENCE = re.compile(r"```[ \t]*(?:json|JSON)?[ \t]*\n?(.*?)```", re.DOTALL)
_THINK = re.compile(r"<think>.*?</think>", re.DOTALL | re.IGNORECASE)
_OPEN_THINK = re.compile(r"<think>.*", re.DOTALL | re.IGNORECASE)


class PlanValidationError(ValueError):
    """The answer is not a valid plan; ``problems`` lists every issue (each names the step and field)."""

    def __init__(self, problems: list[str]) -> None:
        self.problems = list(problems)
        count = f"{len(problems)} problem{'s' if len(problems) != 1 else ''}"
        super().__init__(f"plan rejected ({count}):\n" + "\n".join(f"- {p}" for p in problems))


class _NonFiniteNumber(ValueError):
    pass


def _reject_constant(name: str) -> Any:
    # json accepts NaN / Infinity / -Infinity by default; no plan parameter may be one.
    raise _NonFiniteNumber(f"{name} is not a finite number")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):  # 1e999 parses to inf
        raise _NonFiniteNumber(f"{text} overflows to {value}")
    return value


def _strict_decoder() -> json.JSONDecoder:
    return json.JSONDecoder(parse_constant=_reject_constant, parse_float=_finite_float)


def strip_thinking(text: str) -> str:
    """``text`` without reasoning-model ``<think>...</think>`` blocks (an unclosed one runs to the end)."""
    text = _THINK.sub("", text)
    if "</think>" in text:  # a server that drops the opening tag: everything before the close is thinking
        text = text.rsplit("</think>", 1)[1]
    return _OPEN_THINK.sub("", text)


def _embedded_objects(text: str, decoder: json.JSONDecoder) -> list[Any]:
    """Every JSON object that starts at a ``{`` in prose, outermost first."""
    found, index = [], text.find("{")
    while index != -1:
        try:
            value, end = decoder.raw_decode(text, index)
        except _NonFiniteNumber:
            raise
        except json.JSONDecodeError:
            index = text.find("{", index + 1)
            continue
        found.append(value)
        index = text.find("{", end)
    return found


def extract_plan_json(text: str, max_chars: int | None = None) -> dict[str, Any]:
    """The plan object of an answer: bare JSON, a ```json fenced block, or the first object with "steps" inside
    prose; ``<think>`` blocks are dropped first. NaN / Infinity and answers over ``max_chars`` are rejected."""
    if max_chars is not None and len(text) > max_chars:
        raise PlanValidationError([f"answer: {len(text)} characters, over the limit of {max_chars} "
                                   "(limits.max_text_chars); answer with the JSON plan only"])
    stripped = strip_thinking(text).strip()
    decoder = _strict_decoder()
    candidates = [stripped] + [m.group(1).strip() for m in _FENCE.finditer(stripped)]
    error: Exception | None = None
    try:
        for candidate in candidates:
            try:
                data = decoder.decode(candidate)
            except json.JSONDecodeError as exc:
                error = exc
                continue
            if not isinstance(data, dict):
                raise PlanValidationError([f"answer: the JSON is a {type(data).__name__}, expected an object "
                                           'with "reasoning" and "steps"'])
            return data
        embedded = [value for value in _embedded_objects(stripped, decoder) if isinstance(value, dict)]
    except _NonFiniteNumber as exc:
        raise PlanValidationError([f"answer: {exc}; NaN and Infinity are not allowed, give finite numbers"]) from None
    with_steps = [value for value in embedded if "steps" in value]
    if with_steps or embedded:
        return (with_steps or embedded)[0]
    excerpt = stripped[:200] + ("..." if len(stripped) > 200 else "")
    raise PlanValidationError([f"answer: not JSON ({error}); expected a single JSON object, bare or in a "
                               f"```json block; got: {excerpt!r}"])


def resolve_skill(name: str, library: Mapping[str, SkillEntry]) -> SkillEntry | None:
    """A skill by id or by name, case-insensitively ("Horizontal pull", "horizontal_pull", "HORIZONTAL-PULL")."""
    key = re.sub(r"[\s\-]+", "_", name.strip().lower())
    for skill in library.values():
        if key in (skill.id.lower(), re.sub(r"[\s\-]+", "_", skill.name.strip().lower())):
            return skill
    return None


def parse_plan(text: str, library: Mapping[str, SkillEntry], instruction: str, task: str = "",
               plan_id: str | None = None, scene_objects: Collection[str] | None = None,
               limits: PlanLimits | None = None) -> SkillPlan:
    """Validate ``text`` and return the SkillPlan with schema defaults filled in.

    ``scene_objects`` (the task's object names, e.g. ``VASKConfig.objects_for(task)``) enables the check
    of every ``target_object``; ``limits`` (default: PlanLimits()) bounds the text, the number of steps
    and the move targets (the workspace box). Raises PlanValidationError listing every problem found.
    """
    limits = limits or PlanLimits()
    if len(instruction) > limits.max_text_chars:
        raise PlanValidationError([f"instruction: {len(instruction)} characters, over the limit of "
                                   f"{limits.max_text_chars} (limits.max_text_chars)"])
    data = extract_plan_json(text, limits.max_text_chars)
    problems: list[str] = []
    steps_data = data.get("steps")
    if not isinstance(steps_data, list) or not steps_data:
        raise PlanValidationError(['steps: missing or empty; expected a non-empty list of '
                                   '{"skill": ..., "params": {...}, "description": ...}'])
    if len(steps_data) > limits.max_steps:
        raise PlanValidationError([f"steps: {len(steps_data)} steps, over the limit of {limits.max_steps} "
                                   "(limits.max_steps); the tasks here need at most 6"])
    steps: list[SkillStep] = []
    resolved: list[SkillEntry | None] = []
    for index, step in enumerate(steps_data):
        skill, parsed = _check_step(index, step, library, scene_objects, problems)
        resolved.append(skill)
        if parsed is not None:
            steps.append(parsed)
            problems += _workspace_problems(index, parsed, limits)
    problems += _feasibility_problems(resolved)
    if problems:
        raise PlanValidationError(problems)
    return SkillPlan(plan_id=plan_id or uuid.uuid4().hex, instruction=instruction, steps=steps, task=task)


def _check_step(index: int, step: Any, library: Mapping[str, SkillEntry], scene_objects: Collection[str] | None,
                problems: list[str]) -> tuple[SkillEntry | None, SkillStep | None]:
    where = f"step {index}"
    if not isinstance(step, dict):
        problems.append(f"{where}: must be an object with \"skill\" and \"params\", got {type(step).__name__}")
        return None, None
    name = step.get("skill")
    if not isinstance(name, str) or not name.strip():
        problems.append(f"{where}.skill: missing or not a string")
        return None, None
    skill = resolve_skill(name, library)
    if skill is None:
        problems.append(f"{where}.skill: unknown skill {name!r} (known: {', '.join(library)})")
        return None, None
    where = f"step {index} ({skill.id})"
    unknown_fields = set(step) - {"skill", "params", "description"}
    if unknown_fields:
        problems.append(f"{where}: unknown field(s) {sorted(unknown_fields)} (a step has skill, params, description)")
    description = step.get("description", "")
    if not isinstance(description, str):
        problems.append(f"{where}.description: must be a string")
        description = ""
    params = step.get("params", {})
    if params is None:
        params = {}
    if not isinstance(params, dict):
        problems.append(f"{where}.params: must be an object, got {type(params).__name__}")
        return skill, None
    filled = _check_params(where, skill, params, scene_objects, problems)
    return skill, SkillStep(skill=skill.id, params=filled, description=description)


def _check_params(where: str, skill: SkillEntry, params: dict[str, Any], scene_objects: Collection[str] | None,
                  problems: list[str]) -> dict[str, Any]:
    for name in params:
        if name not in skill.parameters:
            known = ", ".join(skill.parameters) or "none"
            problems.append(f"{where}.params.{name}: unknown parameter (parameters of {skill.id}: {known})")
    for name, schema in skill.parameters.items():
        if name in params:
            problem = _value_problem(params[name], schema)
            if problem:
                problems.append(f"{where}.params.{name}: {problem}")
            elif name == "target_object" and scene_objects is not None and params[name] not in scene_objects:
                problems.append(f"{where}.params.target_object: {params[name]!r} is not an object of this "
                                f"task's scene (known: {', '.join(scene_objects)})")
    for name in skill.required:
        if name not in params:
            problems.append(f"{where}.params.{name}: missing required parameter")
    if skill.required_one_of and not any(all(n in params for n in group) for group in skill.required_one_of):
        alternatives = " or ".join("+".join(group) for group in skill.required_one_of)
        problems.append(f"{where}.params: needs {alternatives}")
    filled = {name: schema["default"] for name, schema in skill.parameters.items() if "default" in schema}
    filled.update((name, value) for name, value in params.items() if name in skill.parameters)
    return filled


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _type_problem(value: Any, kind: str | None) -> str | None:
    checks = {"number": _is_number, "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
              "string": lambda v: isinstance(v, str), "boolean": lambda v: isinstance(v, bool),
              "array": lambda v: isinstance(v, list), "object": lambda v: isinstance(v, dict)}
    if kind is None or kind not in checks or checks[kind](value):
        return None
    return f"expected a {kind}, got {json.dumps(value)}"


def _value_problem(value: Any, schema: Mapping[str, Any]) -> str | None:
    """What is wrong with ``value`` under its schema (type, array length/items, range), or None."""
    kind = schema.get("type")
    problem = _type_problem(value, kind)
    if problem:
        return problem
    if kind == "array":
        length = schema.get("length")
        if length is not None and len(value) != length:
            return f"expected an array of {length} {schema.get('items', 'value')}s, got {len(value)} items"
        for i, item in enumerate(value):
            item_problem = _type_problem(item, schema.get("items"))
            if item_problem:
                return f"item {i}: {item_problem}"
    if _is_number(value):
        low, high = schema.get("minimum"), schema.get("maximum")
        if (low is not None and value < low) or (high is not None and value > high):
            return f"{value} is out of range [{low if low is not None else '-inf'}, " \
                   f"{high if high is not None else 'inf'}]"
    if kind == "string" and not value.strip():
        return "must not be empty"
    return None


def _workspace_problems(index: int, step: SkillStep, limits: PlanLimits) -> list[str]:
    """A position parameter (``*_position_m``, 3 numbers) outside the configured workspace box."""
    problems = []
    for name, value in step.params.items():
        if not name.endswith("position_m") or not isinstance(value, list) or len(value) != 3:
            continue
        if not all(_is_number(v) for v in value):
            continue  # the type check already reported it
        low, high = limits.workspace_min_m, limits.workspace_max_m
        outside = [axis for axis, v, lo, hi in zip("xyz", value, low, high, strict=True) if not lo <= v <= hi]
        if outside:
            problems.append(f"step {index} ({step.skill}).params.{name}: {value} is outside the workspace "
                            f"(axis {', '.join(outside)}; box min {list(low)}, max {list(high)} m, base frame)")
    return problems


def _feasibility_problems(skills: list[SkillEntry | None]) -> list[str]:
    """Simulate the gripper state through the plan; a step whose skill is unknown makes the state unknown."""
    problems = []
    state: str | None = START_GRIPPER_STATE
    for index, skill in enumerate(skills):
        if skill is None:
            state = None
            continue
        if state is not None and state not in skill.gripper_before:
            needed = " or ".join(skill.gripper_before)
            problems.append(f"step {index} ({skill.id}): needs the gripper {needed}, but it is {state}")
        # Assume the skill ran anyway, so later steps are judged against its outcome, not a cascade.
        state = skill.gripper_after or state
    return problems


def plan_json_schema(library: Mapping[str, SkillEntry]) -> dict[str, Any]:
    """The answer format as a JSON Schema (for servers with ``response_format: json_schema``): skill ids from the
    library; parameters are checked by :func:`parse_plan` afterwards, the schema only shapes the answer."""
    step = {"type": "object", "additionalProperties": False, "required": ["skill", "params"],
            "properties": {"skill": {"type": "string", "enum": sorted(library)},
                           "params": {"type": "object"}, "description": {"type": "string"}}}
    return {"type": "object", "additionalProperties": False, "required": ["reasoning", "steps"],
            "properties": {"reasoning": {"type": "string"},
                           "steps": {"type": "array", "minItems": 1, "items": step}}}
