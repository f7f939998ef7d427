"""Token budgets derived from the data: how many tokens a policy may generate for one answer.

A budget shorter than the answers truncates them, and a truncated answer never parses (the format gate then
zeroes every GRPO reward). :func:`answer_budget` is the longest target answer of the given (train) samples in the
policy's own tokenizer, plus its end-of-turn token, plus a margin for answers with more key objects or longer
numbers than any training target. Evaluation (``evaluate.generation.max_new_tokens: 0``) and GRPO rollouts
(``grpo.trainer.max_completion_length: 0``) use it, so a change of tokenizer or data moves the budget with it.

Example:
    >>> class Chars:  # a stand-in tokenizer: one token per character
    ...     eos_token = "$"
    ...     def __call__(self, text, add_special_tokens=False):
    ...         return type("Enc", (), {"input_ids": list(text)})()
    >>> answer_budget(Chars(), ["a" * 99], margin=0.25, minimum=8)
    125
    >>> answer_budget(Chars(), ["ab"], margin=0.25, minimum=8)
    8
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from autodrive_p3.answer import answer_mode, target_text
from autodrive_p3.types import Sample

MARGIN = 0.25  # 25 % above the longest training answer
MINIMUM = 16


def answer_budget(tokenizer, answers: Iterable[str], margin: float = MARGIN, minimum: int = MINIMUM) -> int:
    """``ceil((1 + margin) * longest)`` tokens, ``longest`` = the longest answer + eos; at least ``minimum``."""
    lengths = [len(tokenizer(a + tokenizer.eos_token, add_special_tokens=False).input_ids) for a in answers]
    if not lengths:
        raise ValueError("no answers to derive a token budget from")
    return max(minimum, math.ceil((1 + margin) * max(lengths)))


def sample_budget(tokenizer, samples: Iterable[Sample], mode: str, margin: float = MARGIN) -> int:
    """:func:`answer_budget` of the samples' target answers in ``mode`` (:func:`answer.target_text`; adaptive mode
    may reason: its budget is the detailed one, :func:`answer.answer_mode`)."""
    return answer_budget(tokenizer, [target_text(s, answer_mode(mode)) for s in samples], margin)


def resolve_budget(value: int, tokenizer, samples: Iterable[Sample], mode: str) -> int:
    """``value`` if it is set (> 0), else the budget derived from ``samples`` (0 = derive)."""
    return value if value > 0 else sample_budget(tokenizer, samples, mode)
