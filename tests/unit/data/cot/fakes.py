"""Test doubles for CoT synthesis: Sample fixtures and a real chat-completions HTTP server on 127.0.0.1."""

from __future__ import annotations

import json
import re
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from PIL import Image

from autodrive_p3.config import CotOpenAIConfig
from autodrive_p3.types import KeyObject, Sample


def make_sample(i: int = 0, source: str = "nuscenes", frames_dir: Path | None = None, n_objects: int = 2) -> Sample:
    """A labelled sample; its final frame is written as a tiny JPEG under ``frames_dir`` when given."""
    horizon = 6 if source == "nuscenes" else 8
    size = (448, 252) if source == "nuscenes" else (672, 168)
    objs = [
        KeyObject("car", (50.0 + 60 * k, 100.0, 100.0 + 60 * k, 150.0), ("stop", "straight", "left")[k % 3], 10.0 + k)
        for k in range(n_objects)
    ]
    if n_objects > 1:
        objs[1] = KeyObject("pedestrian", objs[1].bbox_2d, objs[1].action, objs[1].distance)
    frame = f"frames/{source}_{i}.jpg"
    if frames_dir is not None:
        (frames_dir / "frames").mkdir(parents=True, exist_ok=True)
        # colours 40 apart: JPEG wrote (0, 80, 120) and (1, 80, 120) as the same bytes, so two samples shared one
        # perception prompt and the teacher's cache answered the second whenever the first had finished (a flake)
        Image.new("RGB", size, (i * 40 % 255, 80, 120)).save(frames_dir / frame)
    return Sample(
        sample_id=f"{source}-{i}",
        source=source,
        split="train",
        scene="scene-0001",
        frames=(frame,),
        image_size=size,
        speed=4.0 + i * 0.1,
        history=[(0.0, -2.0 * k) for k in range(6 if source == "nuscenes" else 4, 0, -1)],
        command="straight",
        future=[(0.1 * k, 2.0 * k) for k in range(1, horizon + 1)],
        key_objects=objs,
        ego_status=(4.0, 0.0, 0.0, 0.0) if source == "navsim" else (),
        metric_ref=f"ref-{i}",
    )


def echo_answer(prompt: str) -> str:
    """What a well-behaved teacher answers: reasoning plus the labelled answers found in the prompt."""
    if "<think_prediction>" not in prompt:  # perception stage
        answer = re.search(r"Original Answer: (.*?)\nOutput Format:", prompt, re.DOTALL).group(1)
        return f"<think>Let me think, oh I see the key objects.</think>\n<answer>{answer}</answer>"
    pred = re.search(r"Prediction Answer: \n(.*?)\nPlanning Answer:", prompt, re.DOTALL).group(1)
    plan = re.search(r"Planning Answer: \n(.*?)\nOutput Format:", prompt, re.DOTALL).group(1)
    return (
        f"<think_prediction>Each object keeps its motion.</think_prediction>\n<answer_prediction>{pred}"
        f"</answer_prediction>\n<think_planning>Speed times 0.5 s per step.</think_planning>\n"
        f"<answer_planning>{plan}</answer_planning>"
    )


class ChatServer:
    """A chat-completions server on 127.0.0.1 (random port). ``behave(n, body) -> (status, content | None, delay)``.

    ``n`` counts requests from 0; ``requests`` records every request body (for assertions).
    """

    def __init__(self, behave: Callable[[int, dict], tuple[int, str | None, float]]):
        self.behave = behave
        self.requests: list[dict] = []
        self.auth: list[str | None] = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):  # noqa: N802 (http.server API)
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                with server._lock:
                    n = len(server.requests)
                    server.requests.append(body)
                    server.auth.append(self.headers.get("Authorization"))
                status, content, delay = server.behave(n, body)
                if delay:
                    time.sleep(delay)
                payload = (
                    {"choices": [{"message": {"role": "assistant", "content": content}}],
                     "usage": {"prompt_tokens": 100, "completion_tokens": 50}}
                    if status == 200 else {"error": {"message": "boom"}}
                )  # fmt: skip
                data = json.dumps(payload).encode() if content != "<<not json>>" else b"not json"
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (timeout test)

            def log_message(self, *args):
                pass

        self._lock = threading.Lock()
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self._thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def __enter__(self) -> ChatServer:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def prompt_of(body: dict) -> str:
    return next(p["text"] for p in body["messages"][0]["content"] if p["type"] == "text")


def openai_cfg(url: str, **kw) -> CotOpenAIConfig:
    base = dict(
        base_url=url,
        model="teacher",
        api_key_env="P3_TEST_TEACHER_KEY",
        temperature=0.7,
        max_tokens=512,
        timeout_s=20.0,  # generous: the CI machine is shared; the timeout tests set their own
        concurrency=2,
        max_retries=2,
        backoff_s=0.01,
    )
    return CotOpenAIConfig(**{**base, **kw})
