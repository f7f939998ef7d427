"""The one OpenAI-compatible client: what it retries, what it does not, and what it reports (a local server)."""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from autodrive_p3.openai_client import ChatClient, ChatError


class Server:
    """Answers POSTs with the scripted (status, content) pairs in turn; records the Authorization headers."""

    def __init__(self, script):
        self.script, self.auth = list(script), []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):  # noqa: N802 (http.server API)
                self.rfile.read(int(self.headers["Content-Length"]))
                outer.auth.append(self.headers.get("Authorization"))
                status, content = outer.script.pop(0)
                body = json.dumps({"choices": [{"message": {"content": content}}], "usage": {"completion_tokens": 3}})
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.end_headers()
                self.wfile.write(body.encode())

            def log_message(self, *args):
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/v1"

    def __enter__(self):
        threading.Thread(target=self.server.serve_forever, daemon=True).start()
        return self

    def __exit__(self, *exc):
        self.server.shutdown()
        self.server.server_close()


def client(url, retries=3):
    return ChatClient(url, api_key="sk-test", timeout_s=5.0, max_retries=retries, backoff_s=0.0)


def test_retries_429_and_5xx_then_succeeds():
    with Server([(429, None), (503, None), (200, "ok")]) as s, client(s.url) as c:
        r = c.chat({"model": "m", "messages": []})
    assert (r.text, r.completion_tokens, r.requests, r.retries) == ("ok", 3, 3, 2)
    assert set(s.auth) == {"Bearer sk-test"}


def test_other_4xx_fails_at_once():
    with Server([(404, None), (200, "never")]) as s, client(s.url) as c, pytest.raises(ChatError) as e:
        c.chat({"model": "m", "messages": []})
    assert (e.value.reason, e.value.requests, e.value.retries) == ("http_404", 1, 0)
    assert str(e.value).startswith("HTTP 404") and "sk-test" not in str(e.value)


def test_gives_up_after_max_retries_and_passes_null_content():
    with Server([(500, None)] * 2) as s, client(s.url, retries=1) as c, pytest.raises(ChatError) as e:
        c.chat({"model": "m", "messages": []})
    assert (e.value.reason, e.value.requests, e.value.retries) == ("http_500", 2, 1)
    with Server([(200, None)]) as s, client(s.url) as c:
        assert c.chat({"model": "m", "messages": []}).text is None  # the caller decides what an empty answer is
