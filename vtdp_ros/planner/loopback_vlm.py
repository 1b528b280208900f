"""A loopback stand-in for the VLM endpoint: an OpenAI-compatible HTTP server on 127.0.0.1, for tests.

The real planner talks to a paid or self-hosted VLM that cannot run here; this server speaks the same
protocol (``POST /v1/chat/completions``, ``GET /v1/models``) so the client, the retry loop and the plan
validation are exercised over real HTTP. What it answers comes from a *responder*, a callable
``(messages) -> str | RawReply``:

- :func:`keyword_planner` (the default): deterministic keyword rules, NOT a VLM;
- :class:`ScriptedResponder`: scripted answers in order, for fault injection;
- a :class:`RawReply` (e.g. :func:`http_error_reply`, :data:`NOT_JSON_REPLY`) is sent verbatim.

    with LoopbackVLMServer() as server:
        client = ChatCompletionsClient(server.base_url, server.model)
"""

from __future__ import annotations

import dataclasses
import json
import re
import threading
import time
import uuid
from collections.abc import Callable, Collection, Iterable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from vtdp_ros.planner.knowledge_base import INSTRUCTION_PREFIX


@dataclasses.dataclass(frozen=True)
class RawReply:
    """An HTTP answer sent as is (status, body, content type): for error and garbage injection."""

    status: int
    body: bytes
    content_type: str = "application/json"
    headers: tuple[tuple[str, str], ...] = ()  # extra headers, e.g. (("Retry-After", "1"),)


def http_error_reply(status: int = 500, message: str = "the loopback server was told to fail",
                     retry_after: str | None = None) -> RawReply:
    """An OpenAI-style error answer with ``status`` (and a ``Retry-After`` header when given)."""
    body = {"error": {"message": message, "type": "server_error", "code": status}}
    return RawReply(status, json.dumps(body).encode(), headers=(("Retry-After", retry_after),) if retry_after else ())


@dataclasses.dataclass(frozen=True)
class Delayed:
    """An answer sent only after ``delay_s`` (a slow server, for client timeouts)."""

    delay_s: float
    answer: str | RawReply


NOT_JSON_REPLY = RawReply(200, b"<html><body>502 Bad Gateway</body></html>", "text/html")

Responder = Callable[[list[dict[str, Any]]], "str | RawReply | Delayed"]


# ---- the default responder: keyword rules ----------------------------------------------------------------

# One plan per task family, composed from config/skills.yaml's skill ids and config/vask.yaml's scene objects.
_PLANS: dict[str, tuple[str, list[dict[str, Any]]]] = {
    "pour": ("Pouring needs the cup lifted with a gentle normal grip (Grasp), carried above the bowl while "
             "normal, shear and torque forces change with the motion (Move), then tilted so the ball rolls "
             "out while the pads resist the growing torque and shear (Rotate), and turned upright again.",
             [{"skill": "grasp", "params": {"target_object": "cup"}, "description": "grasp the cup by its side"},
              {"skill": "move", "params": {"target_object": "bowl"}, "description": "carry the cup above the bowl"},
              {"skill": "rotate", "params": {"angle_rad": -1.8}, "description": "tilt the cup to pour the ball"},
              {"skill": "rotate", "params": {"angle_rad": 1.8}, "description": "turn the cup upright again"}]),
    "drawer": ("Opening the drawer means clamping its handle and pulling it horizontally: a clamping normal "
               "force and horizontal friction, which is Horizontal pull. Then release the handle (Open), grasp "
               "the object with a gentle normal force (Grasp), carry it above the drawer (Move) and release it.",
               [{"skill": "horizontal_pull", "params": {"target_object": "drawer_handle", "opening_m": 0.12},
                 "description": "pull the drawer open by its handle"},
                {"skill": "open", "params": {}, "description": "release the handle"},
                {"skill": "grasp", "params": {"target_object": "object"}, "description": "grasp the object"},
                {"skill": "move", "params": {"target_object": "drawer"}, "description": "carry it above the drawer"},
                {"skill": "open", "params": {}, "description": "place the object in the drawer"}]),
    "box": ("The lid opens by holding its knob (Grasp, gentle normal force) and swinging it along its arc about "
            "the hinge, where torque and shear on the pads dominate (Open lid). Then release the knob (Open), "
            "grasp the object, carry it above the box (Move) and release it inside.",
            [{"skill": "grasp", "params": {"target_object": "lid_handle", "target_lift_m": 0.0},
              "description": "hold the lid's knob"},
             {"skill": "open_lid", "params": {"target_object": "lid_handle", "lid_angle_rad": 1.35},
              "description": "swing the lid open along its hinge arc"},
             {"skill": "open", "params": {}, "description": "release the knob"},
             {"skill": "grasp", "params": {"target_object": "object"}, "description": "grasp the object"},
             {"skill": "move", "params": {"target_object": "box"}, "description": "carry it above the box"},
             {"skill": "open", "params": {}, "description": "place the object in the box"}]),
    "stack": ("Stacking needs the block lifted with a gentle normal grip (Grasp), carried above the platform "
              "under changing normal, shear and torque forces (Move), and released on it (Open).",
              [{"skill": "grasp", "params": {"target_object": "block"}, "description": "grasp the block"},
               {"skill": "move", "params": {"target_object": "platform"}, "description": "carry it above the platform"},
               {"skill": "open", "params": {}, "description": "release the block on the platform"}]),
}
# Checked in this order: "pour the ball from the cup into the bowl" must not match "box" rules, etc.
_KEYWORDS: list[tuple[str, set[str]]] = [("pour", {"pour"}), ("drawer", {"drawer", "cabinet"}),
                                         ("box", {"box", "lid"}), ("stack", {"stack", "block"})]
APOLOGY = "I'm sorry, I cannot plan this instruction with the skills I know."


def _text_of(message: dict[str, Any]) -> str:
    content = message.get("content")
    if isinstance(content, str):
        return content
    if isinstance(content, list):
        return "\n".join(part.get("text", "") for part in content if isinstance(part, dict))
    return ""


def instruction_of(messages: list[dict[str, Any]]) -> str:
    """The instruction: the ``Instruction:`` line of the latest user message that has one, else its text."""
    users = [m for m in messages if m.get("role") == "user"]
    for message in reversed(users):
        for line in _text_of(message).splitlines():
            if line.startswith(INSTRUCTION_PREFIX):
                return line[len(INSTRUCTION_PREFIX):].strip()
    return _text_of(users[-1]).strip() if users else ""


def keyword_planner(messages: list[dict[str, Any]]) -> str:
    """A deterministic, rule-based stand-in for the VLM. It is NOT a VLM and does not look at the image.

    It reads the instruction (see :func:`instruction_of`), picks one of four task families by keyword
    (pour; drawer/cabinet; box/lid; stack/block) and answers that family's fixed plan as the JSON answer
    format asks, using only skill ids that appear in the system prompt (so it plans "from the skill
    library" it was given). Anything else gets an apology in prose, which fails plan validation, as a
    confused VLM's answer would.
    """
    words = set(re.findall(r"[a-z]+", instruction_of(messages).lower()))
    family = next((name for name, keys in _KEYWORDS if words & keys), None)
    if family is None:
        return APOLOGY
    reasoning, steps = _PLANS[family]
    system = "\n".join(_text_of(m) for m in messages if m.get("role") == "system")
    missing = sorted({step["skill"] for step in steps} - set(re.findall(r"\(id: (\w+)\)", system)))
    if missing:
        return f"I'm sorry, the skill library lacks the skills this task needs: {', '.join(missing)}."
    return json.dumps({"reasoning": reasoning, "steps": steps})


class ScriptedResponder:
    """Answers with ``answers`` in order (strings or RawReply); records every request's messages.

    When the script runs out it raises, which the server answers with HTTP 500.
    """

    def __init__(self, answers: Iterable[str | RawReply | Delayed]) -> None:
        self.answers = list(answers)
        self.requests: list[list[dict[str, Any]]] = []
        self._lock = threading.Lock()

    def __call__(self, messages: list[dict[str, Any]]) -> str | RawReply | Delayed:
        with self._lock:
            self.requests.append(messages)
            if len(self.requests) > len(self.answers):
                raise RuntimeError(f"scripted responder has only {len(self.answers)} answer(s)")
            return self.answers[len(self.requests) - 1]


# ---- the server -------------------------------------------------------------------------------------------


@dataclasses.dataclass
class RecordedRequest:
    method: str
    path: str
    headers: dict[str, str]
    body: Any


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    timeout = 10.0  # a stalled client must not keep a handler thread (and the shutdown) waiting forever

    def log_message(self, format: str, *args: Any) -> None:  # quiet: no access log on stderr
        pass

    def do_GET(self) -> None:  # http.server's naming
        self.server.record(self, None)
        if self.path.rstrip("/") == "/v1/models":
            model = {"id": self.server.model, "object": "model", "created": self.server.created,
                     "owned_by": "vtdp-loopback"}
            self._send_json(200, {"object": "list", "data": [model]})
        else:
            self._send_json(404, _error(f"no route {self.path}", "not_found"))

    def do_POST(self) -> None:
        length = int(self.headers.get("Content-Length") or 0)
        raw = self.rfile.read(length)
        try:
            body = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError):
            body = None
        self.server.record(self, body)
        if self.path.rstrip("/") != "/v1/chat/completions":
            return self._send_json(404, _error(f"no route {self.path}", "not_found"))
        if not isinstance(body, dict) or not isinstance(body.get("messages"), list):
            return self._send_json(400, _error("request body must be JSON with a 'messages' list"))
        response_format = body.get("response_format")
        if response_format is not None:
            kind = response_format.get("type") if isinstance(response_format, dict) else None
            if kind not in self.server.response_formats:  # as servers without JSON mode / json_schema answer
                return self._send_json(400, _error(f"response_format type {kind!r} is not supported by this "
                                                   "server", "invalid_request_error"))
        try:
            answer = self.server.responder(body["messages"])
        except Exception as error:  # the responder's failure is the server's 500, as a real server's would be
            return self._send_json(500, _error(f"responder failed: {error}", "server_error"))
        if isinstance(answer, Delayed):
            time.sleep(answer.delay_s)
            answer = answer.answer
        try:
            if isinstance(answer, RawReply):
                return self._send(answer.status, answer.body, answer.content_type, answer.headers)
            self._send_json(200, self.server.completion(body, answer))
        except (BrokenPipeError, ConnectionResetError):  # the client gave up waiting (its timeout): fine
            pass

    def _send_json(self, status: int, data: Any) -> None:
        self._send(status, json.dumps(data).encode(), "application/json")

    def _send(self, status: int, body: bytes, content_type: str, headers: tuple[tuple[str, str], ...] = ()) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        for name, value in headers:
            self.send_header(name, value)
        self.end_headers()
        self.wfile.write(body)


def _error(message: str, kind: str = "invalid_request_error") -> dict[str, Any]:
    return {"error": {"message": message, "type": kind}}


class _Server(ThreadingHTTPServer):
    daemon_threads = False   # handler threads are joined by server_close(): none outlives the server
    block_on_close = True

    def __init__(self, responder: Responder, model: str, requests: list[RecordedRequest],
                 lock: threading.Lock, response_formats: Collection[str]) -> None:
        super().__init__(("127.0.0.1", 0), _Handler)
        self.responder = responder
        self.response_formats = frozenset(response_formats)
        self.model = model
        self.created = int(time.time())
        self.requests = requests  # owned by LoopbackVLMServer, so it stays readable after close()
        self._lock = lock

    def record(self, handler: _Handler, body: Any) -> None:
        with self._lock:
            self.requests.append(RecordedRequest(handler.command, handler.path, dict(handler.headers.items()), body))

    def completion(self, request: dict[str, Any], content: str) -> dict[str, Any]:
        prompt_chars = len(json.dumps(request.get("messages")))
        usage = {"prompt_tokens": prompt_chars // 4, "completion_tokens": len(content) // 4}  # rough, as chars/4
        usage["total_tokens"] = usage["prompt_tokens"] + usage["completion_tokens"]
        return {"id": f"chatcmpl-{uuid.uuid4().hex[:24]}", "object": "chat.completion", "created": int(time.time()),
                "model": request.get("model") or self.model,
                "choices": [{"index": 0, "message": {"role": "assistant", "content": content},
                             "finish_reason": "stop"}],
                "usage": usage}


class LoopbackVLMServer:
    """The OpenAI-compatible loopback server on 127.0.0.1 (a free port); a context manager."""

    def __init__(self, responder: Responder = keyword_planner, model: str = "loopback-keyword-planner",
                 response_formats: Collection[str] = ("json_schema", "json_object")) -> None:
        """``response_formats``: the ``response_format`` types it accepts; others get HTTP 400, as from a
        server without that JSON mode."""
        self._response_formats = tuple(response_formats)
        self._responder = responder
        self._model = model
        self._server: _Server | None = None
        self._thread: threading.Thread | None = None
        self._requests: list[RecordedRequest] = []
        self._lock = threading.Lock()

    def start(self) -> LoopbackVLMServer:
        if self._server is not None:
            raise RuntimeError("the loopback VLM server is already running")
        self._server = _Server(self._responder, self._model, self._requests, self._lock, self._response_formats)
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05},
                                        name=f"loopback-vlm-{self.port}")
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving, join the serving and handler threads, close the socket."""
        if self._server is None:
            return
        self._server.shutdown()
        assert self._thread is not None
        self._thread.join()
        self._server.server_close()
        self._server = None
        self._thread = None

    def __enter__(self) -> LoopbackVLMServer:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def port(self) -> int:
        if self._server is None:
            raise RuntimeError("the loopback VLM server is not running")
        return self._server.server_address[1]

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}/v1"

    @property
    def model(self) -> str:
        return self._model

    @property
    def requests(self) -> list[RecordedRequest]:
        """Every request received so far (method, path, headers, parsed JSON body or None)."""
        with self._lock:
            return list(self._requests)
