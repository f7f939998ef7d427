"""benchmarks/bench_text_warmup.py's Fourier number-embedding lever: the structure it gives, and only to numbers."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import torch

from autodrive_p3.config import load_params
from autodrive_p3.policy.tiny import build_tiny

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from bench_text_warmup import fourier_number_embeddings, number_tokens  # noqa: E402


def test_fourier_number_embeddings_give_number_tokens_the_structure_of_their_value():
    """Near values get near rows (in the input embedding and the output head); other tokens are untouched."""
    texts = [f"speed {v / 100:.2f} at [[{v % 50}.{v % 97:02d}, 1.{v % 9}]]" for v in range(0, 2000, 7)]
    model, processor = build_tiny(texts, dataclasses.replace(load_params().model.tiny, vocab_size=1500), seed=0)
    tok = processor.tokenizer
    weights = (model.get_input_embeddings().weight, model.get_output_embeddings().weight)
    before = [w.detach().clone() for w in weights]
    ids = number_tokens(tok)
    assert {"7", "8", "40", "05"} <= set(ids.values()) and all(d.isdigit() for d in ids.values())
    assert fourier_number_embeddings(model, tok, scale=3.0) == len(ids)
    by_digits = {d: i for i, d in ids.items()}
    others = torch.tensor([i for i in range(len(tok)) if i not in ids])
    for w, old in zip(weights, before, strict=True):
        w = w.detach()
        assert torch.equal(w[others], old[others])  # the rest of the vocabulary keeps its random rows
        row = {d: torch.nn.functional.normalize(w[i], dim=0) for d, i in by_digits.items()}
        assert float(row["7"] @ row["8"]) > float(row["7"] @ row["40"]) + 0.2  # value structure...
        random_rows = {d: torch.nn.functional.normalize(old[i], dim=0) for d, i in by_digits.items()}
        assert abs(float(random_rows["7"] @ random_rows["8"])) < 0.4  # ...that random rows do not have
