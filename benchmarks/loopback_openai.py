"""An OpenAI-compatible ``/v1/chat/completions`` server on 127.0.0.1 answering with a loaded HF policy.

For the inference benchmark (``bench_inference.py``): the ``openai`` generation backend's real request path (HTTP,
JSON, the JPEG-sequence video data URL, bounded concurrency) against a local server, where no vLLM is installed.
It reads what ``policy.generate.OpenAIBackend`` sends (one ``video_url`` part + the prompt text, ``max_tokens``,
``temperature``, ``top_p``), decodes the frames and answers with ``policy.generate.hf_generate`` (one request at a
time: one model), with ``usage.completion_tokens``. It is not a serving engine: no continuous batching, so its Hz
is a lower bound of what vLLM gets from the same model.

Example:
    with LoopbackServer(model, processor) as server:
        OpenAIBackend(replace(cfg, backend="openai", base_url=server.url), root).generate(samples, "fast")
"""

from __future__ import annotations

import base64
import io
import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from PIL import Image

from autodrive_p3.config import GenerationConfig
from autodrive_p3.policy.generate import hf_generate


def _frames(url: str) -> list[Image.Image]:
    header, data = url.split(",", 1)
    if header != "data:video/jpeg;base64":
        raise ValueError(f"video_url: expected a data:video/jpeg;base64 URL, got {header[:40]!r}")
    return [Image.open(io.BytesIO(base64.b64decode(f))).convert("RGB") for f in data.split(",")]


class LoopbackServer:
    """``ThreadingHTTPServer`` on 127.0.0.1 (a free port); ``url`` is its ``/v1`` base URL; a context manager."""

    def __init__(self, model, processor, served_model: str = "p3-policy") -> None:
        lock = threading.Lock()
        self.requests = 0
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def _send(self, status: int, payload: dict) -> None:
                body = json.dumps(payload).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def do_POST(self):  # noqa: N802 (http.server API)
                if self.path != "/v1/chat/completions":
                    return self._send(404, {"error": {"message": f"no route {self.path}"}})
                try:
                    body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                    if body.get("model") != served_model:
                        return self._send(404, {"error": {"message": f"model {body.get('model')!r} not served"}})
                    video, text = body["messages"][0]["content"]
                    frames = _frames(video["video_url"]["url"])
                    cfg = GenerationConfig(
                        "hf", int(body["max_tokens"]), float(body["temperature"]), float(body["top_p"]), 1, 1, "",
                        served_model, 1.0,
                    )  # fmt: skip
                except (KeyError, ValueError, TypeError) as e:
                    return self._send(400, {"error": {"message": f"bad request: {e}"}})
                with lock:  # one model: one generate at a time
                    [(answer, n)] = hf_generate(model, processor, [text["text"]], [frames], cfg)
                    outer.requests += 1
                return self._send(
                    200,
                    {
                        "object": "chat.completion",
                        "model": served_model,
                        "choices": [{"index": 0, "message": {"role": "assistant", "content": answer}}],
                        "usage": {"completion_tokens": n},
                    },
                )

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/v1"
        self._thread = threading.Thread(target=self.server.serve_forever, daemon=True)

    def __enter__(self) -> LoopbackServer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.shutdown()
        self.server.server_close()
