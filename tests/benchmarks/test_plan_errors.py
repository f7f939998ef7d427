"""benchmarks/plan_errors.py: the per-section answer loss counts each section's tokens, and only those."""

from __future__ import annotations

import sys
from pathlib import Path

from autodrive_p3.answer import MODES, target_text
from autodrive_p3.config import load_params
from autodrive_p3.data.prompts import prompt_text
from autodrive_p3.policy.model import load_policy
from autodrive_p3.policy.tiny import save_tiny
from autodrive_p3.training.sft import IGNORE, text_example
from tests.factories import make_samples

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from plan_errors import SECTIONS, section_losses  # noqa: E402


def test_section_losses_cover_each_answer_section(tmp_path):
    samples = make_samples(tmp_path, "nuscenes", 2) + make_samples(tmp_path, "navsim", 1)
    texts = [prompt_text(s, m) + target_text(s, m) for s in samples for m in MODES]
    model, proc = load_policy(save_tiny(tmp_path / "base", texts, load_params().model.tiny, seed=0))
    out = section_losses(model, proc, samples)
    assert set(out) == set(SECTIONS)
    answer_tokens = sum(sum(t != IGNORE for t in text_example(proc, s, "fast")[1]) for s in samples)
    counted = sum(n for _, n in out.values())
    assert all(n > 0 and loss > 0 for loss, n in out.values())
    # the think sections, the line breaks between sections and the end of turn are not in any answer section
    assert counted < answer_tokens
    planning = sum(
        len(proc.tokenizer(target_text(s, "fast").split("<answer_planning>")[1]).input_ids) for s in samples
    )
    assert abs(out["planning"][1] - planning) <= 2 * len(samples)  # its tokens, up to the tag's merges at the edges
