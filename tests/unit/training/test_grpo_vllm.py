"""vLLM rollouts vs HF: the log-probs of the same completion must agree (a known failure mode of peers).

Needs a GPU and a running server of the model under test (docs/grpo.md, "vLLM rollouts")::

    CUDA_VISIBLE_DEVICES=0 infra/vllm/serve.sh rollout models/sft     # trl vllm-serve, infra/vllm environment
    VLLM_SERVER_URL=http://127.0.0.1:8000 VLLM_MODEL_DIR=models/sft pytest -m gpu tests/unit/training/test_grpo_vllm.py
"""

from __future__ import annotations

import os

import pytest
import torch

URL = os.environ.get("VLLM_SERVER_URL")
MODEL_DIR = os.environ.get("VLLM_MODEL_DIR", "models/sft")
MEAN_ABS_TOL = 0.05  # nats per token; bf16 vLLM vs fp32 HF on the same tokens stays well under this


@pytest.mark.gpu
@pytest.mark.skipif(not URL, reason="set VLLM_SERVER_URL to a running `trl vllm-serve` of VLLM_MODEL_DIR")
def test_vllm_and_hf_log_probs_of_the_same_completion_agree():
    import requests
    from trl.generation.vllm_client import parse_logprobs

    from autodrive_p3.policy.model import load_policy

    model, processor = load_policy(MODEL_DIR, dtype=torch.float32, device="cuda")
    msgs = [{"role": "user", "content": [{"type": "text", "text": "Ego Future Action is go straight. Plan."}]}]
    text = processor.apply_chat_template(msgs, tokenize=False, add_generation_prompt=True)
    prompt = processor.tokenizer(text).input_ids
    info = requests.get(f"{URL}/v1/models", timeout=30).json()
    body = {
        "model": info["data"][0]["id"],
        "prompt": [prompt],
        "max_tokens": 32,
        "temperature": 1.0,
        "logprobs": 0,
        "return_token_ids": True,
        "return_tokens_as_token_ids": True,
        "seed": 0,
    }
    choice = requests.post(f"{URL}/v1/completions", json=body, timeout=120).json()["choices"][0]
    completion = choice["token_ids"]
    vllm_lp = torch.tensor([lp[0] for lp in parse_logprobs([choice["logprobs"]])[0][0]])
    ids = torch.tensor([prompt + completion], device="cuda")
    with torch.no_grad():
        logits = model(input_ids=ids).logits[0, len(prompt) - 1 : -1].float()
    hf_lp = torch.log_softmax(logits, -1).gather(-1, ids[0, len(prompt) :, None])[:, 0].cpu()
    diff = (hf_lp - vllm_lp).abs()
    assert len(completion) > 0
    assert diff.mean() < MEAN_ABS_TOL, f"mean |HF - vLLM| = {diff.mean():.4f} nats/token (max {diff.max():.4f})"
