"""The ``openai`` teacher: chat completions against any OpenAI-compatible endpoint (e.g. ``vllm serve``).

* The paper's prompts (:mod:`.prompts`), the final frame as a base64 ``data:`` URL, one user message per stage.
* Bounded concurrency (a thread pool over one :class:`autodrive_p3.openai_client.ChatClient`), the client's one
  retry policy (exponential backoff on 408/409/425/429, 5xx, timeouts and connection errors; other 4xx fail at
  once), a progress bar.
* A per-request cache on disk keyed by the inputs (model, stage, prompt text, image SHA-256, sampling params,
  attempt): a rerun only asks for what is missing, so an interrupted stage resumes. Only successful responses are
  cached; writes are atomic.
* Token (``usage``) and latency accounting in ``stats``.
* The API key comes from the environment variable named in params (``api_key_env``); it is sent as a bearer
  token and never logged, cached or shown in ``repr``.
"""

from __future__ import annotations

import base64
import hashlib
import json
import mimetypes
import os
import threading
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from tqdm import tqdm

from autodrive_p3.atomic import write_text
from autodrive_p3.config import CotOpenAIConfig
from autodrive_p3.data.cot.prompts import perception_prompt, prediction_planning_prompt
from autodrive_p3.data.cot.teacher import Perceived, StageOutput
from autodrive_p3.openai_client import ChatClient, ChatError
from autodrive_p3.types import Sample


class OpenAITeacher:
    """Teacher over ``POST {base_url}/chat/completions``."""

    name = "openai"

    def __init__(
        self,
        cfg: CotOpenAIConfig,
        cache_dir: str | Path | None = None,
        image_root: str | Path = ".",
        progress: bool = True,
    ) -> None:
        self.cfg = cfg
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        self.image_root = Path(image_root)
        self.progress = progress
        self._api_key = os.environ.get(cfg.api_key_env, "") if cfg.api_key_env else ""
        self._lock = threading.Lock()
        self.stats = {"requests": 0, "retries": 0, "cache_hits": 0, "failures": 0, "prompt_tokens": 0,
                      "completion_tokens": 0, "latency_s": 0.0}  # fmt: skip

    def __repr__(self) -> str:
        return f"OpenAITeacher(base_url={self.cfg.base_url!r}, model={self.cfg.model!r})"

    # -- the two stages ------------------------------------------------------------------------------------------

    def perception(self, samples: Sequence[Sample], attempt: int) -> list[StageOutput]:
        jobs = [(s, "perception", perception_prompt(s)) for s in samples]
        return self._run(jobs, attempt)

    def prediction_planning(
        self, samples: Sequence[Sample], perceived: Sequence[Perceived], attempt: int
    ) -> list[StageOutput]:
        jobs = [
            (s, "prediction_planning", prediction_planning_prompt(s, p.objects, p.think))
            for s, p in zip(samples, perceived, strict=True)
        ]
        return self._run(jobs, attempt)

    # -- requests ------------------------------------------------------------------------------------------------

    def _run(self, jobs: list[tuple[Sample, str, str]], attempt: int) -> list[StageOutput]:
        if not jobs:
            return []
        cfg = self.cfg
        client = ChatClient(
            cfg.base_url, self._api_key, cfg.timeout_s, cfg.max_retries, cfg.backoff_s, cfg.concurrency
        )
        with client, ThreadPoolExecutor(max_workers=self.cfg.concurrency) as pool:
            futures = [pool.submit(self._ask, client, s, stage, prompt, attempt) for s, stage, prompt in jobs]
            desc = f"cot/{jobs[0][1]} (attempt {attempt})"
            return [f.result() for f in tqdm(futures, desc=desc, disable=not self.progress, leave=False)]

    def _ask(self, client: ChatClient, sample: Sample, stage: str, prompt: str, attempt: int) -> StageOutput:
        image = self.image_root / sample.frames[-1]  # the final frame, as in the paper's prompts
        try:
            data = image.read_bytes()
        except OSError as e:
            return self._failed(f"image:{type(e).__name__}: {image}")
        key = self._key(stage, prompt, hashlib.sha256(data).hexdigest(), attempt)
        cached = self._cache_get(key)
        if cached is not None:
            with self._lock:
                self.stats["cache_hits"] += 1
            return StageOutput(cached["text"], None, cached["prompt_tokens"], cached["completion_tokens"], 0.0, True)
        mime = mimetypes.guess_type(image.name)[0] or "image/jpeg"
        url = f"data:{mime};base64,{base64.b64encode(data).decode()}"
        body = {
            "model": self.cfg.model,
            "messages": [
                {
                    "role": "user",
                    "content": [{"type": "image_url", "image_url": {"url": url}}, {"type": "text", "text": prompt}],
                }
            ],  # fmt: skip
            "temperature": self.cfg.temperature,
            "max_tokens": self.cfg.max_tokens,
        }
        try:
            r = client.chat(body)
        except ChatError as e:
            self._count(e.requests, e.retries, e.latency_total_s)
            return self._failed(e.reason)
        self._count(r.requests, r.retries, r.latency_total_s)
        if r.text is None:
            return self._failed("bad_response")
        out = StageOutput(r.text, None, r.prompt_tokens, r.completion_tokens, r.latency_s)
        with self._lock:
            self.stats["prompt_tokens"] += out.prompt_tokens
            self.stats["completion_tokens"] += out.completion_tokens
        self._cache_put(key, out)
        return out

    def _count(self, requests: int, retries: int, latency_s: float) -> None:
        with self._lock:
            self.stats["requests"] += requests
            self.stats["retries"] += retries
            self.stats["latency_s"] += latency_s

    def _failed(self, error: str) -> StageOutput:
        with self._lock:
            self.stats["failures"] += 1
        return StageOutput(None, error)

    # -- cache ---------------------------------------------------------------------------------------------------

    def _key(self, stage: str, prompt: str, image_sha: str, attempt: int) -> str:
        parts = {"model": self.cfg.model, "stage": stage, "prompt": prompt, "image": image_sha, "attempt": attempt,
                 "temperature": self.cfg.temperature, "max_tokens": self.cfg.max_tokens}  # fmt: skip
        return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()

    def _cache_get(self, key: str) -> dict[str, Any] | None:
        if self.cache_dir is None:
            return None
        path = self.cache_dir / key[:2] / f"{key}.json"
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError):
            return None

    def _cache_put(self, key: str, out: StageOutput) -> None:
        if self.cache_dir is None:
            return
        rec = {"text": out.text, "prompt_tokens": out.prompt_tokens, "completion_tokens": out.completion_tokens}
        write_text(self.cache_dir / key[:2] / f"{key}.json", json.dumps(rec))
