"""A real vLLM server answers like the HF backend (greedy) on the same prompts and frames (GPU nodes only).

Start the server first (infra/vllm/serve.sh infer MODEL_DIR), then:
    P3_VLLM_URL=http://127.0.0.1:8000/v1 P3_VLLM_MODEL=MODEL_DIR pytest -m gpu tests/unit/policy/test_vllm_gpu.py
"""

from __future__ import annotations

import os
from dataclasses import replace

import pytest

from autodrive_p3.config import load_params
from autodrive_p3.policy.generate import HFBackend, OpenAIBackend
from autodrive_p3.policy.model import load_policy
from tests.factories import make_samples

pytestmark = pytest.mark.gpu


@pytest.mark.skipif(not os.environ.get("P3_VLLM_URL"), reason="set P3_VLLM_URL / P3_VLLM_MODEL to a running server")
def test_vllm_server_matches_hf(tmp_path):
    import torch

    cfg = replace(load_params().evaluate.generation, base_url=os.environ["P3_VLLM_URL"], max_new_tokens=64)
    samples = make_samples(tmp_path, "nuscenes", 2) + make_samples(tmp_path, "navsim", 2)
    model, processor = load_policy(os.environ["P3_VLLM_MODEL"], dtype=torch.bfloat16, device="cuda")
    local = HFBackend(model, processor, replace(cfg, batch_size=1), tmp_path).generate(samples, "fast")
    remote = OpenAIBackend(cfg, tmp_path).generate(samples, "fast")
    # bf16 kernels differ between vLLM and transformers: compare the first tokens' worth of text, not all of it.
    for a, b in zip(local, remote, strict=True):
        assert a.text[:40] == b.text[:40], (a.sample_id, a.text[:80], b.text[:80])
