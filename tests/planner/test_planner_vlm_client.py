"""The chat-completions client against the loopback server: real HTTP on 127.0.0.1."""

import json
import socket
import threading
import time
import urllib.request

import pytest

from vtdp_ros.planner.loopback_vlm import NOT_JSON_REPLY, LoopbackVLMServer, RawReply, http_error_reply
from vtdp_ros.planner.vlm_client import ChatCompletionsClient, VLMConnectionError, VLMResponseError

MESSAGES = [{"role": "system", "content": "be brief"}, {"role": "user", "content": "hello"}]


def _no_proxy_get(url):
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    with opener.open(url, timeout=10) as response:
        return json.loads(response.read())


def test_client_returns_the_content_and_sends_the_request():
    seen = []
    with LoopbackVLMServer(lambda messages: seen.append(messages) or "plan text", model="m1") as server:
        client = ChatCompletionsClient(server.base_url, "m1", temperature=0.0, max_tokens=64)
        assert client.complete(MESSAGES) == "plan text"
        (request,) = server.requests
    assert seen == [MESSAGES]
    assert request.method == "POST" and request.path == "/v1/chat/completions"
    assert request.body == {"model": "m1", "messages": MESSAGES, "temperature": 0.0, "max_tokens": 64}
    assert "Authorization" not in request.headers  # no key, no header


def test_client_sends_the_bearer_key():
    with LoopbackVLMServer(lambda messages: "ok") as server:
        ChatCompletionsClient(server.base_url, server.model, api_key="sk-loopback").complete(MESSAGES)
        assert server.requests[0].headers["Authorization"] == "Bearer sk-loopback"


def test_server_answers_in_the_openai_format():
    with LoopbackVLMServer(lambda messages: "hi", model="loop") as server:
        models = _no_proxy_get(server.base_url + "/models")
        request = urllib.request.Request(server.base_url + "/chat/completions", method="POST",
                                         data=json.dumps({"model": "loop", "messages": MESSAGES}).encode(),
                                         headers={"Content-Type": "application/json"})
        opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
        with opener.open(request, timeout=10) as response:
            completion = json.loads(response.read())
    assert models["object"] == "list" and models["data"][0]["id"] == "loop"
    assert completion["object"] == "chat.completion" and completion["model"] == "loop"
    assert completion["id"].startswith("chatcmpl-") and isinstance(completion["created"], int)
    assert completion["choices"][0]["message"] == {"role": "assistant", "content": "hi"}
    assert completion["choices"][0]["finish_reason"] == "stop"
    assert set(completion["usage"]) == {"prompt_tokens", "completion_tokens", "total_tokens"}


def test_http_500_is_a_response_error_with_the_servers_message():
    with LoopbackVLMServer(lambda messages: http_error_reply(500, "model overloaded")) as server:
        client = ChatCompletionsClient(server.base_url, server.model)
        with pytest.raises(VLMResponseError, match=r"HTTP 500 .*model overloaded") as info:
            client.complete(MESSAGES)
        assert str(info.value).startswith(f"{server.base_url}/chat/completions: HTTP 500")


def test_a_failing_responder_is_an_http_500():
    def broken(messages):
        raise KeyError("no plan")

    with LoopbackVLMServer(broken) as server:
        with pytest.raises(VLMResponseError, match=r"HTTP 500 .*responder failed"):
            ChatCompletionsClient(server.base_url, server.model).complete(MESSAGES)


def test_non_json_answer_is_a_response_error():
    with LoopbackVLMServer(lambda messages: NOT_JSON_REPLY) as server:
        with pytest.raises(VLMResponseError, match=r"response is not JSON: <html>"):
            ChatCompletionsClient(server.base_url, server.model).complete(MESSAGES)


@pytest.mark.parametrize("body, match", [
    ({"object": "chat.completion", "choices": []}, "response has no choices"),
    ({"error": {"message": "bad key"}}, "response has error .*bad key"),
    ({"choices": [{"message": {"role": "assistant", "content": ""}, "finish_reason": "length"}]},
     "no message content \\(finish_reason 'length'\\)"),
    ([1, 2], "not a JSON object"),
])
def test_completion_without_content_is_a_response_error(body, match):
    with LoopbackVLMServer(lambda messages: RawReply(200, json.dumps(body).encode())) as server:
        with pytest.raises(VLMResponseError, match=match):
            ChatCompletionsClient(server.base_url, server.model).complete(MESSAGES)


def test_content_parts_are_joined():
    body = {"choices": [{"message": {"role": "assistant", "content": [{"type": "text", "text": "a"},
                                                                      {"type": "text", "text": "b"}]}}]}
    with LoopbackVLMServer(lambda messages: RawReply(200, json.dumps(body).encode())) as server:
        assert ChatCompletionsClient(server.base_url, server.model).complete(MESSAGES) == "ab"


def test_connection_refused_names_the_url():
    with LoopbackVLMServer() as server:
        base_url = server.base_url
    # The server is closed: its port refuses connections now.
    with pytest.raises(VLMConnectionError, match=rf"cannot reach {base_url}/chat/completions"):
        ChatCompletionsClient(base_url, "m", timeout_s=5).complete(MESSAGES)


def test_a_silent_server_is_a_timeout():
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)  # accepts (via the backlog) but never answers
    try:
        url = f"http://127.0.0.1:{listener.getsockname()[1]}/v1"
        with pytest.raises(VLMConnectionError, match=r"no answer within 0.3 s"):
            ChatCompletionsClient(url, "m", timeout_s=0.3).complete(MESSAGES)
    finally:
        listener.close()


def test_the_server_leaves_no_thread_or_socket_behind():
    before = set(threading.enumerate())
    with LoopbackVLMServer(lambda messages: "ok") as server:
        client = ChatCompletionsClient(server.base_url, server.model)
        results = []
        workers = [threading.Thread(target=lambda: results.append(client.complete(MESSAGES))) for _ in range(4)]
        for worker in workers:
            worker.start()
        for worker in workers:
            worker.join()
        port = server.port
        assert any(t.name.startswith("loopback-vlm-") for t in threading.enumerate())
    assert results == ["ok"] * 4
    assert set(threading.enumerate()) <= before
    with pytest.raises(ConnectionRefusedError):
        socket.create_connection(("127.0.0.1", port), timeout=2).close()
    assert len(server.requests) == 4  # the record outlives the server


def test_closing_waits_for_a_request_in_progress():
    started = threading.Event()

    def slow(messages):
        started.set()
        time.sleep(0.3)
        return "late"

    before = set(threading.enumerate())
    with LoopbackVLMServer(slow) as server:
        body = json.dumps({"model": "m", "messages": MESSAGES}).encode()
        sock = socket.create_connection(("127.0.0.1", server.port), timeout=5)
        sock.sendall(b"POST /v1/chat/completions HTTP/1.0\r\nContent-Type: application/json\r\n"
                     + f"Content-Length: {len(body)}\r\n\r\n".encode() + body)
        assert started.wait(5)
    # close() joined the handler thread: it answered, and nothing is left running.
    assert set(threading.enumerate()) <= before
    reply = sock.recv(65536)
    sock.close()
    assert reply.startswith(b"HTTP/1.0 200")
