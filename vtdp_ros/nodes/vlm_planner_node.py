"""vlm_planner_node: VASK planning. A TaskRequest on /vask/task_request + the newest D415 colour frame ->
a validated SkillPlan on /vtdp/skill_plan (latched); progress and failures as SkillStatus on
/vask/planner_status (step_index -1).

The core is vtdp_ros.planner.service.PlanningWorker: it plans on its own thread (seconds per request
with a real VLM), so camera frames keep arriving meanwhile. Frames are taken raw (CDR bytes) and
deserialized only when a request needs one. The ``planner`` parameter picks the backend (default
config/vask.yaml ``planner``: grounded, offline; smollm2; keyword, the loopback rule-table fixture;
endpoint). Endpoint parameters default to config/vask.yaml's ``vlm`` section (``base_url``/``model`` empty:
none configured); the API key is read from the environment variable named by ``api_key_env``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from msgs_py import semantic
from msgs_py import topics as T
from msgs_py.errors import MessageFormatError
from msgs_py.images import msg_to_image
from vtdp_ros.nodes.common import declare, publisher, subscription
from vtdp_ros.planner.backends import open_planner
from vtdp_ros.planner.knowledge_base import load_vask_config
from vtdp_ros.planner.service import LatestFrame, PlanningWorker
from vtdp_ros.skills.library import load_skill_library

DEFAULT_IMAGE_TIMEOUT_S = 2.0


def rgb_from_cdr(data: bytes) -> np.ndarray:
    """An rgb8 or bgr8 sensor_msgs/Image in CDR bytes -> RGB uint8 (H, W, 3); MessageFormatError otherwise."""
    msg = deserialize_message(data, T.CAMERA_COLOR.msg_class)
    if msg.encoding not in ("rgb8", "bgr8"):
        raise MessageFormatError("encoding", f"expected rgb8 or bgr8, got {msg.encoding!r}")
    image = msg_to_image(msg)
    return np.ascontiguousarray(image[:, :, ::-1] if msg.encoding == "bgr8" else image)


class VLMPlannerNode(Node):
    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("vlm_planner", **node_kwargs)
        config = load_vask_config()
        vlm = config.vlm
        p = declare(
            self,
            {
                "planner": "",  # empty: endpoint when base_url is set, else config/vask.yaml planner
                "base_url": vlm.base_url,
                "model": vlm.model,
                "api_key_env": vlm.api_key_env,
                "timeout_s": vlm.timeout_s,
                "max_plan_attempts": vlm.max_plan_attempts,
                "image_timeout_s": DEFAULT_IMAGE_TIMEOUT_S,
            },
        )
        library = load_skill_library()
        # The backend stays open for the node's life (the keyword fixture's loopback server runs meanwhile).
        planner = str(p["planner"]) or ("endpoint" if p["base_url"] else config.planner)
        self._backend_context = open_planner(
            planner,
            config,
            library,
            base_url=p["base_url"] or None,
            model=p["model"] or None,
            api_key_env=p["api_key_env"],
            timeout_s=float(p["timeout_s"]),
            max_plan_attempts=int(p["max_plan_attempts"]),
        )
        backend = self._backend_context.__enter__()
        config = backend.config
        self._plan_pub = publisher(self, T.SKILL_PLAN)
        self._status_pub = publisher(self, T.PLANNER_STATUS)
        self.frames = LatestFrame()
        self.worker = PlanningWorker(
            config,
            library,
            backend.client,
            self.frames,
            to_rgb=rgb_from_cdr,
            on_plan=lambda plan: self._plan_pub.publish(semantic.encode(plan)),
            on_status=lambda status: self._status_pub.publish(semantic.encode(status)),
            log=self._log,
            image_timeout_s=float(p["image_timeout_s"]),
            image_source=T.CAMERA_COLOR.name,
        )
        # Only the newest frame matters; raw: an idle planner does not deserialize 30 frames a second.
        subscription(self, T.CAMERA_COLOR, self.frames.put, qos="sensor_latest", raw=True)
        subscription(self, T.PLAN_REQUEST, self._on_request)
        key = "set" if config.vlm.api_key() else "unset: no Authorization header"
        auth = f" (API key from ${config.vlm.api_key_env}: {key})" if backend.name == "endpoint" else ""
        self.get_logger().info(
            f"planning with the {backend.name} planner: {backend.describe()}{auth}; requests on "
            f"{T.PLAN_REQUEST.name}, plans on {T.SKILL_PLAN.name}"
        )

    def _on_request(self, msg: Any) -> None:
        try:
            request = semantic.decode(msg, expected=semantic.TaskRequest)
        except MessageFormatError as error:
            self.worker.reject("", f"rejected task request on {T.PLAN_REQUEST.name}: {error}")
            return
        self.worker.submit(request)

    def _log(self, level: str, text: str) -> None:
        # One call site per severity: rclpy's logger refuses a call site whose severity changes.
        if level == "error":
            self.get_logger().error(text)
        elif level == "warn":
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)

    def close(self) -> None:
        """Stop the worker (a request in flight to a slow VLM is abandoned after a few seconds)."""
        if not self.worker.close(timeout_s=5.0):
            self.get_logger().warning("the planning thread is still waiting for the VLM; leaving it behind")
        self._backend_context.__exit__(None, None, None)


def main(argv: list[str] | None = None) -> int:
    from vtdp_ros.nodes.common import run_main

    return run_main(lambda: [VLMPlannerNode()], argv)


if __name__ == "__main__":
    raise SystemExit(main())
