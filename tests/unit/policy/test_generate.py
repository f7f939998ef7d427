"""Generation backends: hf batched generate, and the openai client against a real HTTP server on 127.0.0.1."""

from __future__ import annotations

import base64
import io
import json
import threading
import time
from dataclasses import replace
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from PIL import Image

from autodrive_p3.answer import MODES, target_text
from autodrive_p3.config import GenerationConfig, load_params
from autodrive_p3.data.prompts import prompt_text
from autodrive_p3.policy.generate import GenerationError, HFBackend, OpenAIBackend, hf_generate
from autodrive_p3.policy.model import load_policy
from autodrive_p3.policy.tiny import save_tiny
from tests.factories import make_samples

CFG = GenerationConfig("hf", 12, 0.0, 1.0, 2, 2, "", "p3-policy", 30.0)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("gen")
    samples = make_samples(root, "nuscenes", 3) + make_samples(root, "navsim", 2)
    texts = [prompt_text(s, m) + target_text(s, m) for s in samples for m in MODES]
    model, processor = load_policy(save_tiny(root / "base", texts, load_params().model.tiny, seed=0))
    return root, samples, model, processor


class FakeVLLM:
    """An OpenAI-compatible server answering from the HF backend; records what it was sent."""

    def __init__(self, model, processor, status: int = 200) -> None:
        self.bodies: list[dict] = []
        self.inflight = self.max_inflight = 0
        lock = threading.Lock()
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                with lock:
                    fake.bodies.append(body)
                    fake.inflight += 1
                    fake.max_inflight = max(fake.max_inflight, fake.inflight)
                time.sleep(0.1)  # let requests overlap, so the concurrency bound is exercised
                if status != 200 or self.path != "/v1/chat/completions":
                    self.send_response(status if status != 200 else 404)
                    self.end_headers()
                    with lock:
                        fake.inflight -= 1
                    return
                video, text = body["messages"][0]["content"]
                header, data = video["video_url"]["url"].split(",", 1)
                assert header == "data:video/jpeg;base64"
                frames = [Image.open(io.BytesIO(base64.b64decode(f))).convert("RGB") for f in data.split(",")]
                cfg = replace(CFG, max_new_tokens=body["max_tokens"], temperature=body["temperature"])
                with lock:  # one model, one generate at a time
                    [(answer, n)] = hf_generate(model, processor, [text["text"]], [frames], cfg)
                    fake.inflight -= 1
                payload = json.dumps(
                    {
                        "choices": [{"message": {"role": "assistant", "content": answer}}],
                        "usage": {"completion_tokens": n},
                    }
                ).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(payload)))
                self.end_headers()
                self.wfile.write(payload)

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.server.shutdown()
        self.server.server_close()


def test_hf_batched_matches_one_by_one(world):
    root, samples, model, processor = world
    batched = HFBackend(model, processor, CFG, root).generate(samples, "fast")
    single = HFBackend(model, processor, replace(CFG, batch_size=1), root).generate(samples, "fast")
    assert [g.sample_id for g in batched] == [s.sample_id for s in samples]  # input order, across benchmarks
    assert [g.text for g in batched] == [g.text for g in single]  # left padding does not change greedy answers
    assert all(0 < g.new_tokens <= CFG.max_new_tokens and g.latency_s > 0 for g in batched)


def test_openai_backend_against_a_local_server(world):
    root, samples, model, processor = world
    with FakeVLLM(model, processor) as server:
        cfg = replace(CFG, backend="openai", base_url=server.url, concurrency=2)
        remote = OpenAIBackend(cfg, root).generate(samples, "fast")
    local = HFBackend(model, processor, replace(CFG, batch_size=1), root).generate(samples, "fast")
    # Same prompts, same frames (JPEG bytes decode to the same pixels), same greedy sampling: same answers.
    assert [g.text for g in remote] == [g.text for g in local]
    assert [g.new_tokens for g in remote] == [g.new_tokens for g in local]
    assert server.max_inflight == 2  # bounded, and actually concurrent
    body = server.bodies[0]
    assert body["model"] == "p3-policy" and body["temperature"] == 0.0
    assert body["media_io_kwargs"] == {"video": {"fps": 2.0, "num_frames": -1}}
    assert body["mm_processor_kwargs"] == {"min_pixels": 112896, "max_pixels": 112896}
    n_frames = sorted(len(b["messages"][0]["content"][0]["video_url"]["url"].split(",")) - 1 for b in server.bodies)
    assert n_frames == [4, 4, 6, 6, 6]


def test_openai_backend_reports_server_errors(world):
    root, samples, model, processor = world
    with FakeVLLM(model, processor, status=400) as server:
        cfg = replace(CFG, backend="openai", base_url=server.url)
        with pytest.raises(GenerationError, match=f"{samples[0].sample_id}: HTTP 400"):
            OpenAIBackend(cfg, root).generate(samples[:1], "fast")


def test_hf_image_only_prompts_carry_one_image_not_the_clip(world):
    root, samples, model, processor = world
    grids = []
    hook = model.model.visual.register_forward_pre_hook(
        lambda mod, args, kwargs: grids.append(kwargs["grid_thw"].tolist()), with_kwargs=True
    )
    try:
        out = HFBackend(model, processor, CFG, root, image_only=True).generate(samples[:2], "fast")
        clip = HFBackend(model, processor, CFG, root).generate(samples[:2], "fast")
    finally:
        hook.remove()
    assert [g.sample_id for g in out] == [s.sample_id for s in samples[:2]] == [g.sample_id for g in clip]
    # image: one 448x252 frame = (1 temporal, 18 x 32 patches of 14 px); video: 6 frames = 3 temporal groups
    assert grids[0] == [[1, 18, 32], [1, 18, 32]]
    assert grids[-1] == [[3, 18, 32], [3, 18, 32]]


def test_openai_backend_sends_the_key_from_its_configured_variable(monkeypatch):
    cfg = replace(CFG, backend="openai", base_url="http://127.0.0.1:9/v1", api_key_env="P3_TEST_VLLM_KEY")
    monkeypatch.setenv("OPENAI_API_KEY", "not-this-one")
    monkeypatch.setenv("P3_TEST_VLLM_KEY", "s3cret")
    assert OpenAIBackend(cfg).headers() == {"Authorization": "Bearer s3cret"}  # was always "Bearer EMPTY"
    monkeypatch.delenv("P3_TEST_VLLM_KEY")
    assert OpenAIBackend(cfg).headers() == {}  # no key: no header, never a made-up one
    assert OpenAIBackend(replace(cfg, api_key_env="")).headers() == {}
