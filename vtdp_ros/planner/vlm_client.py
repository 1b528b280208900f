"""A minimal OpenAI-compatible chat-completions client (standard library only).

Any server that speaks ``POST {base_url}/chat/completions`` works: vLLM, Ollama, llama.cpp, a hosted API.
Failures are typed: :class:`VLMConnectionError` when the server cannot be reached (names the URL),
:class:`VLMResponseError` when it answers with an error status or something that is not a completion.
"""

from __future__ import annotations

import json
import urllib.error
import urllib.parse
import urllib.request
from typing import Any

from vtdp_ros.planner.knowledge_base import VLMEndpoint

_EXCERPT_CHARS = 500
# Loopback endpoints never go through a proxy: a local test server must not be sent off the machine.
_LOOPBACK_HOSTS = {"127.0.0.1", "localhost", "::1"}


class VLMError(RuntimeError):
    """The VLM could not produce an answer."""


class VLMConnectionError(VLMError):
    """The endpoint was not reachable: refused, unresolvable, timed out, or the connection dropped."""


class VLMResponseError(VLMError):
    """The endpoint answered, but not with a usable completion (HTTP error, not JSON, no content)."""


def _excerpt(raw: bytes | str) -> str:
    text = raw.decode("utf-8", "replace") if isinstance(raw, bytes) else raw
    text = " ".join(text.split())
    return text if len(text) <= _EXCERPT_CHARS else text[:_EXCERPT_CHARS] + "..."


class ChatCompletionsClient:
    """Sends ``messages`` to ``{base_url}/chat/completions`` and returns the assistant's content string."""

    def __init__(self, base_url: str, model: str, api_key: str | None = None, timeout_s: float = 60.0,
                 temperature: float | None = 0.0, max_tokens: int | None = None) -> None:
        self.url = base_url.rstrip("/") + "/chat/completions"
        self.model = model
        self.api_key = api_key
        self.timeout_s = timeout_s
        self.temperature = temperature
        self.max_tokens = max_tokens
        host = urllib.parse.urlsplit(self.url).hostname or ""
        handlers = [urllib.request.ProxyHandler({})] if host in _LOOPBACK_HOSTS else []
        self._opener = urllib.request.build_opener(*handlers)

    @classmethod
    def from_endpoint(cls, endpoint: VLMEndpoint) -> ChatCompletionsClient:
        """A client for config/vask.yaml's ``vlm`` section; the key comes from ``endpoint.api_key_env``."""
        return cls(endpoint.base_url, endpoint.model, api_key=endpoint.api_key(), timeout_s=endpoint.timeout_s,
                   temperature=endpoint.temperature, max_tokens=endpoint.max_tokens)

    def complete(self, messages: list[dict[str, Any]]) -> str:
        """One chat completion; raises VLMConnectionError / VLMResponseError naming the problem."""
        body: dict[str, Any] = {"model": self.model, "messages": messages}
        if self.temperature is not None:
            body["temperature"] = self.temperature
        if self.max_tokens is not None:
            body["max_tokens"] = self.max_tokens
        headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if self.api_key:
            headers["Authorization"] = f"Bearer {self.api_key}"
        request = urllib.request.Request(self.url, data=json.dumps(body).encode("utf-8"), headers=headers,
                                         method="POST")
        raw = self._send(request)
        return self._content(raw)

    def _send(self, request: urllib.request.Request) -> bytes:
        try:
            with self._opener.open(request, timeout=self.timeout_s) as response:
                return response.read()
        except urllib.error.HTTPError as error:  # before URLError: it is one, but the server did answer
            detail = _excerpt(error.read() or b"") or "(empty body)"
            raise VLMResponseError(f"{self.url}: HTTP {error.code} {error.reason}: {detail}") from None
        except urllib.error.URLError as error:
            reason = error.reason
            if isinstance(reason, TimeoutError):
                raise VLMConnectionError(f"{self.url}: no answer within {self.timeout_s} s") from None
            raise VLMConnectionError(f"cannot reach {self.url}: {reason}") from None
        except TimeoutError:  # a timeout while reading the answer is not wrapped in URLError
            raise VLMConnectionError(f"{self.url}: no answer within {self.timeout_s} s") from None
        except OSError as error:  # e.g. the server closed the connection without answering
            raise VLMConnectionError(f"{self.url}: connection failed: {error!r}") from None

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
