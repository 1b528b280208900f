"""A minimal OpenAI-compatible chat-completions client (standard library only).

Any server that speaks ``POST {base_url}/chat/completions`` works: vLLM, Ollama, llama.cpp, DashScope's
compatible mode, Ark, a hosted API. Failures are typed (all :class:`VLMError`, i.e. infrastructure, never a
planning failure): :class:`VLMConnectionError` when the server cannot be reached (names the URL; its
subclass :class:`VLMTimeoutError` when it did not answer in time), :class:`VLMResponseError` when it answers
with an error status (:class:`VLMHTTPError`, with the status) or something that is not a completion.

Transient failures (HTTP 429, 5xx, timeouts, a dropped connection) are retried with exponential backoff,
honouring ``Retry-After``, within a total waiting budget; ``stats`` counts every retry and failure by kind.
``response_format`` asks for JSON (``json_schema``, else ``json_object``) and falls back when the server
rejects it with HTTP 400.
"""

from __future__ import annotations

import collections
import email.utils
import json
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable
from typing import Any

from vtdp_ros.planner.knowledge_base import RESPONSE_FORMATS, VLMEndpoint

_EXCERPT_CHARS = 500
# Loopback endpoints never go through a proxy: a local test server must not be sent off the machine.
_LOOPBACK_HOSTS = {"127.0.0.1", "localhost", "::1"}


class VLMError(RuntimeError):
    """The VLM could not produce an answer."""


class VLMConnectionError(VLMError):
    """The endpoint was not reachable: refused, unresolvable, timed out, or the connection dropped."""


class VLMTimeoutError(VLMConnectionError):
    """The endpoint did not answer within ``timeout_s``."""


class VLMResponseError(VLMError):
    """The endpoint answered, but not with a usable completion (HTTP error, not JSON, no content)."""


class VLMHTTPError(VLMResponseError):
    """The endpoint answered with an HTTP error status; ``retry_after_s`` from its Retry-After header."""

    def __init__(self, message: str, status: int, retry_after_s: float | None = None, body: str = "") -> None:
        super().__init__(message)
        self.status = status
        self.retry_after_s = retry_after_s
        self.body = body


RETRYABLE_STATUS = frozenset({408, 409, 425, 429, 500, 502, 503, 504})


def error_kind(error: VLMError) -> str:
    """A short counter key for an infrastructure error: http_429, http_503, timeout, connection, bad_response."""
    if isinstance(error, VLMHTTPError):
        return f"http_{error.status}"
    if isinstance(error, VLMTimeoutError):
        return "timeout"
    if isinstance(error, VLMConnectionError):
        return "connection"
    return "bad_response"


def _retryable(error: VLMError) -> bool:
    if isinstance(error, VLMHTTPError):
        return error.status in RETRYABLE_STATUS
    # A timeout or a dropped connection is worth another try; a refused or unresolvable endpoint is not.
    return isinstance(error, VLMTimeoutError) or getattr(error, "transient", False)


def parse_retry_after(value: str | None, now: float | None = None) -> float | None:
    """Retry-After as seconds (delta-seconds or an HTTP date); None when absent or unreadable."""
    if not value:
        return None
    value = value.strip()
    try:
        seconds = float(value)
    except ValueError:
        try:
            when = email.utils.parsedate_to_datetime(value)
        except (TypeError, ValueError):
            return None
        seconds = when.timestamp() - (time.time() if now is None else now)
    return max(0.0, seconds) if seconds == seconds else None  # NaN -> None


def _excerpt(raw: bytes | str) -> str:
    text = raw.decode("utf-8", "replace") if isinstance(raw, bytes) else raw
    text = " ".join(text.split())
    return text if len(text) <= _EXCERPT_CHARS else text[:_EXCERPT_CHARS] + "..."


class ChatCompletionsClient:
    """Sends ``messages`` to ``{base_url}/chat/completions`` and returns the assistant's content string."""

    def __init__(self, base_url: str, model: str, api_key: str | None = None, timeout_s: float = 60.0,
                 temperature: float | None = 0.0, max_tokens: int | None = None, max_retries: int = 0,
                 retry_backoff_s: float = 1.0, retry_budget_s: float = 60.0, response_format: str = "none",
                 json_schema: dict[str, Any] | None = None, sleep: Callable[[float], None] = time.sleep) -> None:
        if not base_url or not model:
            raise ValueError("no VLM endpoint configured: give a base URL and a model (--base-url/--model or "
                             "vlm.base_url/vlm.model in config/vask.yaml)")
        if response_format not in RESPONSE_FORMATS:
            raise ValueError(f"response_format: expected one of {', '.join(RESPONSE_FORMATS)}, got {response_format!r}")
        self.url = base_url.rstrip("/") + "/chat/completions"
        self.model = model
        self.api_key = api_key
        self.timeout_s = timeout_s
        self.temperature = temperature
        self.max_tokens = max_tokens
        self.max_retries = max_retries
        self.retry_backoff_s = retry_backoff_s
        self.retry_budget_s = retry_budget_s
        # The JSON modes to try, best first; a 400 that names response_format drops to the next one.
        modes = {"auto": ["json_schema", "json_object", "none"], "json_schema": ["json_schema", "json_object", "none"],
                 "json_object": ["json_object", "none"], "none": ["none"]}[response_format]
        self._formats = [m for m in modes if m != "json_schema" or json_schema is not None]
        self.json_schema = json_schema
        self._sleep = sleep
        self.stats: collections.Counter[str] = collections.Counter()  # cumulative: retries, errors by kind
        host = urllib.parse.urlsplit(self.url).hostname or ""
        handlers = [urllib.request.ProxyHandler({})] if host in _LOOPBACK_HOSTS else []
        self._opener = urllib.request.build_opener(*handlers)

    @classmethod
    def from_endpoint(cls, endpoint: VLMEndpoint, json_schema: dict[str, Any] | None = None) -> ChatCompletionsClient:
        """A client for config/vask.yaml's ``vlm`` section; the key comes from ``endpoint.api_key_env``."""
        return cls(endpoint.base_url, endpoint.model, api_key=endpoint.api_key(), timeout_s=endpoint.timeout_s,
                   temperature=endpoint.temperature, max_tokens=endpoint.max_tokens,
                   max_retries=endpoint.max_retries, retry_backoff_s=endpoint.retry_backoff_s,
                   retry_budget_s=endpoint.retry_budget_s, response_format=endpoint.response_format,
                   json_schema=json_schema)

    @property
    def response_format(self) -> str:
        """The JSON mode requests are sent with now (after any fall-back)."""
        return self._formats[0]

    def complete(self, messages: list[dict[str, Any]]) -> str:
        """One chat completion, retried on transient errors; raises a VLMError subclass naming the problem."""
        waited_s = 0.0
        retries = 0
        while True:
            try:
                return self._complete_once(messages)
            except VLMError as error:
                self.stats[error_kind(error)] += 1
                if not _retryable(error) or retries >= self.max_retries:
                    if retries:
                        raise _annotated(error, f"gave up after {retries} retr{'y' if retries == 1 else 'ies'}") \
                            from None
                    raise
                retry_after = error.retry_after_s if isinstance(error, VLMHTTPError) else None
                wait_s = retry_after if retry_after is not None else self.retry_backoff_s * 2 ** retries
                if waited_s + wait_s > self.retry_budget_s:
                    self.stats["retry_budget_exhausted"] += 1
                    raise _annotated(error, f"not retried: waiting {wait_s:g} s more would exceed the retry "
                                            f"budget of {self.retry_budget_s:g} s") from None
                self._sleep(wait_s)
                waited_s += wait_s
                retries += 1
                self.stats["retries"] += 1

    def _complete_once(self, messages: list[dict[str, Any]]) -> str:
        while True:
            body = self._body(messages)
            try:
                return self._content(self._send(self._request(body)))
            except VLMHTTPError as error:
                # A server without JSON mode / json_schema answers 400: step down to the next mode.
                if error.status == 400 and len(self._formats) > 1 and "response_format" in body:
                    self.stats[f"response_format_{self._formats[0]}_rejected"] += 1
                    self._formats.pop(0)
                    continue
                raise

    def _body(self, messages: list[dict[str, Any]]) -> dict[str, Any]:
        body: dict[str, Any] = {"model": self.model, "messages": messages}
        if self.temperature is not None:
            body["temperature"] = self.temperature
        if self.max_tokens is not None:
            body["max_tokens"] = self.max_tokens
        mode = self._formats[0]
        if mode == "json_schema":
            body["response_format"] = {"type": "json_schema",
                                       "json_schema": {"name": "skill_plan", "schema": self.json_schema}}
        elif mode == "json_object":
            body["response_format"] = {"type": "json_object"}
        return body

    def _request(self, body: dict[str, Any]) -> urllib.request.Request:
        headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if self.api_key:
            headers["Authorization"] = f"Bearer {self.api_key}"
        return urllib.request.Request(self.url, data=json.dumps(body).encode("utf-8"), headers=headers, method="POST")

    def _send(self, request: urllib.request.Request) -> bytes:
        try:
            with self._opener.open(request, timeout=self.timeout_s) as response:
                return response.read()
        except urllib.error.HTTPError as error:  # before URLError: it is one, but the server did answer
            detail = _excerpt(error.read() or b"") or "(empty body)"
            retry_after = parse_retry_after(error.headers.get("Retry-After") if error.headers else None)
            raise VLMHTTPError(f"{self.url}: HTTP {error.code} {error.reason}: {detail}", error.code, retry_after,
                               detail) from None
        except urllib.error.URLError as error:
            reason = error.reason
            if isinstance(reason, TimeoutError):
                raise VLMTimeoutError(f"{self.url}: no answer within {self.timeout_s} s") from None
            raise VLMConnectionError(f"cannot reach {self.url}: {reason}") from None
        except TimeoutError:  # a timeout while reading the answer is not wrapped in URLError
            raise VLMTimeoutError(f"{self.url}: no answer within {self.timeout_s} s") from None
        except OSError as error:  # e.g. the server closed the connection without answering
            dropped = VLMConnectionError(f"{self.url}: connection failed: {error!r}")
            dropped.transient = True  # type: ignore[attr-defined]  # reset/closed mid-answer: worth a retry
            raise dropped from None

    def _content(self, raw: bytes) -> str:
        try:
            data = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise VLMResponseError(f"{self.url}: response is not JSON: {_excerpt(raw) or '(empty body)'}") from None
        if not isinstance(data, dict):
            raise VLMResponseError(f"{self.url}: response is not a JSON object: {_excerpt(raw)}")
        choices = data.get("choices")
        if not isinstance(choices, list) or not choices:
            problem = f"error {data['error']}" if "error" in data else "no choices"
            raise VLMResponseError(f"{self.url}: response has {problem}: {_excerpt(raw)}")
        message = choices[0].get("message") if isinstance(choices[0], dict) else None
        content = message.get("content") if isinstance(message, dict) else None
        if isinstance(content, list):  # some servers answer with content parts
            content = "".join(part.get("text", "") for part in content if isinstance(part, dict))
        if not isinstance(content, str) or not content.strip():
            reason = choices[0].get("finish_reason") if isinstance(choices[0], dict) else None
            raise VLMResponseError(f"{self.url}: response has no message content (finish_reason {reason!r}): "
                                   f"{_excerpt(raw)}")
        return content



def _annotated(error: VLMError, note: str) -> VLMError:
    """``error`` with ``note`` appended to its message, same type and fields (so callers still tell kinds apart)."""
    if isinstance(error, VLMHTTPError):
        return VLMHTTPError(f"{error} ({note})", error.status, error.retry_after_s, error.body)
    annotated = type(error)(f"{error} ({note})")
    if getattr(error, "transient", False):
        annotated.transient = True  # type: ignore[attr-defined]
    return annotated
