"""VASK planner core (ROS-free): knowledge base, VLM client, plan validation and the planning loop.

A VLM plans a task as a sequence of atomic skills from config/skills.yaml, given the knowledge base in
config/vask.yaml, an instruction and an RGB image; plans are validated (schema and gripper-state
feasibility, NaN/Infinity, length, workspace) and rejected plans are sent back for correction. Backends
(``backends.open_planner``): ``grounded`` (offline default: MiniLM grounding + search), ``smollm2`` (offline
local LLM, constrained decoding), ``keyword`` (``loopback_vlm``: a local rule-table stand-in for the VLM
endpoint, a test fixture) and ``endpoint`` (an OpenAI-compatible VLM, with retries and JSON mode).
"""

from vtdp_ros.planner.knowledge_base import (
    PLANNERS,
    PlanLimits,
    VASKConfig,
    build_messages,
    build_system_prompt,
    load_vask_config,
)
from vtdp_ros.planner.plan_validation import PlanValidationError, parse_plan
from vtdp_ros.planner.vask import PlanningFailedError, PlanResult, UnplannableInstructionError, plan_task
from vtdp_ros.planner.vlm_client import (
    ChatCompletionsClient,
    VLMConnectionError,
    VLMError,
    VLMHTTPError,
    VLMResponseError,
    VLMTimeoutError,
)

__all__ = [
    "PLANNERS", "ChatCompletionsClient", "PlanLimits", "PlanResult", "PlanValidationError", "PlanningFailedError",
    "UnplannableInstructionError", "VASKConfig", "VLMConnectionError", "VLMError", "VLMHTTPError",
    "VLMResponseError", "VLMTimeoutError", "build_messages", "build_system_prompt", "load_vask_config",
    "parse_plan", "plan_task",
]
