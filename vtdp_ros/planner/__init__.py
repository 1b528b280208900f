"""VASK planner core (ROS-free): knowledge base, VLM client, plan validation and the planning loop.

A VLM plans a task as a sequence of atomic skills from config/skills.yaml, given the knowledge base in
config/vask.yaml, an instruction and an RGB image; plans are validated (schema and gripper-state
feasibility) and rejected plans are sent back to the VLM for correction. ``loopback_vlm`` is a local,
rule-based stand-in for the VLM endpoint, for tests.
"""

from vtdp_ros.planner.knowledge_base import VASKConfig, build_messages, build_system_prompt, load_vask_config
from vtdp_ros.planner.plan_validation import PlanValidationError, parse_plan
from vtdp_ros.planner.vask import PlanningFailedError, PlanResult, plan_task
from vtdp_ros.planner.vlm_client import ChatCompletionsClient, VLMConnectionError, VLMError, VLMResponseError

__all__ = [
    "ChatCompletionsClient", "PlanResult", "PlanValidationError", "PlanningFailedError", "VASKConfig",
    "VLMConnectionError", "VLMError", "VLMResponseError", "build_messages", "build_system_prompt",
    "load_vask_config", "parse_plan", "plan_task",
]
