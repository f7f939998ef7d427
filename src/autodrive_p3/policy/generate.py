"""Generation backends behind one interface: ``generate(samples, mode) -> [Generation]``.

* ``hf``: transformers ``generate`` in process, batched per benchmark (frames of one size per batch), left-padded.
* ``openai``: an OpenAI-compatible ``/v1/chat/completions`` client for ``vllm serve`` of the same model folder
  (``infra/vllm/serve.sh infer``), with bounded concurrency. The clip goes as one ``video_url`` data URL
  ``data:video/jpeg;base64,<frame 1>,<frame 2>,...`` (vLLM's JPEG-sequence video format; the stored JPEG bytes are
  sent as they are) and ``media_io_kwargs.video = {fps: 2, num_frames: -1}`` so the server keeps every frame and
  stamps them at 2 fps (its JPEG-sequence default is 1 fps). min = max pixels go as ``mm_processor_kwargs``.
  Requests go through :class:`autodrive_p3.openai_client.ChatClient` (the one retry policy, shared with the CoT
  teacher); a failure after the retries raises :class:`GenerationError`.

Both use the same prompt text (:mod:`autodrive_p3.data.prompts`) and the same sampling parameters; greedy
(temperature 0) by default for evaluation. Latency per sample is wall time (hf: the batch's time divided by its
size; openai: the request's round trip).

Example:
    >>> b = OpenAIBackend(GenerationConfig("openai", 16, 0.0, 1.0, 1, 2, "http://127.0.0.1:1/v1", "p3-policy", 5))
    >>> b.cfg.served_model
    'p3-policy'
"""

from __future__ import annotations

import base64
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import torch
from PIL import Image

from autodrive_p3.answer import Mode
from autodrive_p3.config import GenerationConfig
from autodrive_p3.data.prompts import FPS, encode_clips, frame_pixels, load_frames, prompt_text
from autodrive_p3.openai_client import ChatClient, ChatError
from autodrive_p3.types import Sample


@dataclass(frozen=True)
class Generation:
    """One answer: raw text, wall-clock latency (s), generated tokens (as counted by the backend)."""

    sample_id: str
    text: str
    latency_s: float
    new_tokens: int


class GenerationError(RuntimeError):
    """The backend failed (server unreachable, HTTP error): an infrastructure failure, not an unparsable answer."""


Progress = Callable[[int], object]  # called with the number of samples just answered (a progress bar's update)


class Backend(Protocol):
    name: str
    perceives: bool  # answers perception / prediction (models do; trajectory-only baselines do not)

    def generate(self, samples: list[Sample], mode: Mode, progress: Progress | None = None) -> list[Generation]: ...


def user_messages(text: str, part: str = "video") -> list[dict]:
    return [{"role": "user", "content": [{"type": part}, {"type": "text", "text": text}]}]


def hf_generate(
    model, processor, texts: list[str], clips: list[list[Image.Image]], cfg: GenerationConfig, image: bool = False
):
    """One batched ``generate`` call: user prompt texts + clips -> ``[(answer text, new token count)]``.

    ``image``: each clip's last frame as one image part instead of the video (the image-only ablation's input,
    as ``training.grpo.grpo_rows`` builds it).
    """
    if image:
        convs = [user_messages(t, "image") for t in texts]
        rendered = [processor.apply_chat_template(c, tokenize=False, add_generation_prompt=True) for c in convs]
        processor.tokenizer.padding_side = "left"
        batch = processor(text=rendered, images=[c[-1] for c in clips], padding=True, return_tensors="pt")
    else:
        batch = encode_clips(processor, [user_messages(t) for t in texts], clips, generation=True)
    batch = batch.to(model.device)
    sampling = (
        {"do_sample": False}
        if cfg.temperature == 0
        else {"do_sample": True, "temperature": cfg.temperature, "top_p": cfg.top_p}
    )
    tok = processor.tokenizer
    with torch.inference_mode():
        out = model.generate(
            **batch, max_new_tokens=cfg.max_new_tokens, pad_token_id=tok.pad_token_id, top_k=None, **sampling
        )
    new = out[:, batch["input_ids"].shape[1] :]
    stop = {tok.pad_token_id, tok.eos_token_id}
    counts = [next((i + 1 for i, t in enumerate(row.tolist()) if t in stop), len(row)) for row in new]
    return list(zip(tok.batch_decode(new, skip_special_tokens=True), counts, strict=True))


class HFBackend:
    """transformers ``generate`` on a loaded policy; ``root``: where sample frame paths are relative to."""

    name = "hf"
    perceives = True

    def __init__(
        self, model, processor, cfg: GenerationConfig, root: str | Path = ".", image_only: bool = False
    ) -> None:
        self.model, self.processor, self.cfg, self.root = model.eval(), processor, cfg, root
        self.image_only = image_only  # the last frame as one image (a model trained by the image_only variant)

    def generate(self, samples: list[Sample], mode: Mode, progress: Progress | None = None) -> list[Generation]:
        if self.cfg.temperature > 0:
            torch.manual_seed(0)
        by_size: dict[tuple[int, int], list[int]] = {}
        for i, s in enumerate(samples):
            by_size.setdefault(tuple(s.image_size), []).append(i)
        out: list[Generation | None] = [None] * len(samples)
        for idx in by_size.values():
            for k in range(0, len(idx), self.cfg.batch_size):
                chunk = [samples[i] for i in idx[k : k + self.cfg.batch_size]]
                t0 = time.perf_counter()
                answers = hf_generate(
                    self.model,
                    self.processor,
                    [prompt_text(s, mode) for s in chunk],
                    [load_frames(s, self.root) for s in chunk],
                    self.cfg,
                    image=self.image_only,
                )
                per = (time.perf_counter() - t0) / len(chunk)
                for i, s, (text, n) in zip(idx[k : k + self.cfg.batch_size], chunk, answers, strict=True):
                    out[i] = Generation(s.sample_id, text, per, n)
                if progress:
                    progress(len(chunk))
        return out  # type: ignore[return-value]


def video_data_url(paths: Iterable[str | Path]) -> str:
    """vLLM's JPEG-sequence video: the frames' JPEG bytes, base64, comma-separated after one media type."""
    return "data:video/jpeg;base64," + ",".join(base64.b64encode(Path(p).read_bytes()).decode() for p in paths)


class OpenAIBackend:
    """Chat-completions client for an OpenAI-compatible server (``vllm serve``).

    The API key is read from the environment variable ``cfg.api_key_env`` and sent as a bearer token; with the
    variable unset or empty, no Authorization header is sent (a local vLLM without ``--api-key``).
    """

    name = "openai"
    perceives = True

    def __init__(
        self, cfg: GenerationConfig, root: str | Path = ".", retries: int = 2, backoff_s: float = 0.5
    ) -> None:
        self.cfg, self.root, self.retries, self.backoff_s = cfg, Path(root), retries, backoff_s
        self.url = cfg.base_url.rstrip("/") + "/chat/completions"

    def api_key(self) -> str:
        """The key in the variable ``cfg.api_key_env`` names ("" for none: then no header is sent)."""
        return os.environ.get(self.cfg.api_key_env, "") if self.cfg.api_key_env else ""

    def headers(self) -> dict[str, str]:
        """The request headers: the bearer token from ``cfg.api_key_env`` when that variable holds one."""
        key = self.api_key()
        return {"Authorization": f"Bearer {key}"} if key else {}

    def request_body(self, sample: Sample, mode: Mode) -> dict:
        px = frame_pixels(sample)
        for rel in sample.frames:
            if Path(rel).suffix.lower() not in (".jpg", ".jpeg"):
                raise GenerationError(f"{rel}: the openai backend sends JPEG frames only")
        content = [
            {"type": "video_url", "video_url": {"url": video_data_url(self.root / f for f in sample.frames)}},
            {"type": "text", "text": prompt_text(sample, mode)},
        ]
        return {
            "model": self.cfg.served_model,
            "messages": [{"role": "user", "content": content}],
            "max_tokens": self.cfg.max_new_tokens,
            "temperature": self.cfg.temperature,
            "top_p": self.cfg.top_p,
            "seed": 0,
            "media_io_kwargs": {"video": {"fps": FPS, "num_frames": -1}},
            "mm_processor_kwargs": {"min_pixels": px, "max_pixels": px},
        }

    def _answer(self, client: ChatClient, sample: Sample, mode: Mode) -> Generation:
        try:
            r = client.chat(self.request_body(sample, mode))
        except ChatError as e:
            raise GenerationError(f"{self.url}: sample {sample.sample_id}: {e}") from None
        return Generation(sample.sample_id, r.text or "", r.latency_s, r.completion_tokens)

    def generate(self, samples: list[Sample], mode: Mode, progress: Progress | None = None) -> list[Generation]:
        key = self.api_key()
        with (
            ChatClient(
                self.cfg.base_url, key, self.cfg.timeout_s, self.retries, self.backoff_s, self.cfg.concurrency
            ) as client,
            ThreadPoolExecutor(max_workers=self.cfg.concurrency) as pool,
        ):
            out = []
            for g in pool.map(lambda s: self._answer(client, s, mode), samples):  # in input order
                out.append(g)
                if progress:
                    progress(1)
            return out


def make_backend(
    cfg: GenerationConfig, model_dir: str | Path, root: str | Path = ".", image_only: bool = False
) -> Backend:
    """The configured backend; ``hf`` loads ``model_dir`` (GPU if available), ``openai`` expects it served.

    ``image_only``: prompts carry the clip's last frame as one image (hf only).
    """
    if cfg.backend == "openai":
        if image_only:
            raise GenerationError("image-only prompts (the image_only variant) are served by the hf backend only")
        return OpenAIBackend(cfg, root)
    from autodrive_p3.policy.model import load_policy

    device = "cuda" if torch.cuda.is_available() else None
    model, processor = load_policy(model_dir, dtype=torch.bfloat16 if device else None, device=device)
    return HFBackend(model, processor, cfg, root, image_only)
