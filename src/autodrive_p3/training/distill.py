"""Rejection-sampling distillation (P3-10): the P3-GRPO model answers each train prompt K times, the answers whose
P3 reward passes a threshold are kept, and a student is fine-tuned on them (fast: think sections emptied, the
paper's fast format; detailed: whole).

The pieces here are pure and small; the stage (``stages/distill.py``) wires them to the existing generation
backend (:class:`autodrive_p3.policy.generate.HFBackend`), the P3 rewards (:func:`autodrive_p3.rewards.build_rewards`)
and the SFT trainer (:func:`autodrive_p3.training.sft.build_trainer` with ``targets``).

* :func:`normalized_rewards`: each completion's weighted P3 reward divided by the weights of the terms that apply
  to it (PDMS only on NAVSIM), so one threshold in [0, 1] means the same on both benchmarks.
* :func:`rejection_filter`: keep an answer when it parses and its reward is at least the threshold; the kept
  text is the student's target, think sections emptied in fast mode (:func:`empty_thinks`).
* :func:`distill_mode`: the teacher's prompt mode and the check that the student's mode can be distilled from it.

Example:
    >>> text = ('<think_perception>a car</think_perception><answer_perception>[]</answer_perception>'
    ...         '<think_prediction>it goes</think_prediction><answer_prediction>[]</answer_prediction>'
    ...         '<think_planning>keep lane</think_planning><answer_planning>[[0, 1]]</answer_planning>')
    >>> empty_thinks(text).startswith('<think_perception></think_perception><answer_perception>[]')
    True
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autodrive_p3.answer import parse
from autodrive_p3.policy.trained_mode import ModeMismatchError, read_trained_mode, resolve_mode
from autodrive_p3.types import Sample

_THINK = re.compile(r"<(think_perception|think_prediction|think_planning)>.*?</\1>", re.DOTALL)


def empty_thinks(text: str) -> str:
    """``text`` with the body of each think section removed; the answer sections are kept verbatim.

    ``text`` must be a well-formed P3 answer (so each think tag occurs once, in order); anything else raises.
    """
    if not parse(text):
        raise ValueError(f"not a well-formed P3 answer: {parse(text).reason}")
    out = _THINK.sub(lambda m: f"<{m.group(1)}></{m.group(1)}>", text)
    fast = parse(out)
    if not fast or not fast.is_fast:  # the regex and the parser must agree on what a think section is
        raise ValueError("emptying the think sections did not leave a fast answer")
    return out


def normalized_rewards(
    funcs: Sequence[Callable[..., list]], weights: Sequence[float], completions: list[str], rows: list[dict]
) -> list[float]:
    """Per completion: sum(w * r) / sum(w) over the reward terms that apply to it (a term returning None, PDMS on a
    nuScenes row, is left out of both), in [0, 1] for rewards in [0, 1]. ``rows``: the completions' Sample rows (the
    columns the rewards read)."""
    if len(funcs) != len(weights):
        raise ValueError(f"{len(funcs)} rewards but {len(weights)} weights")
    if len(rows) != len(completions):
        raise ValueError(f"{len(rows)} rows for {len(completions)} completions")
    if not completions:
        return []
    cols = {k: [r[k] for r in rows] for k in rows[0]}
    total = [0.0] * len(completions)
    applied = [0.0] * len(completions)
    for func, w in zip(funcs, weights, strict=True):
        for i, v in enumerate(func(completions, **cols)):
            if v is not None:
                total[i] += w * v
                applied[i] += w
    return [t / a if a > 0 else 0.0 for t, a in zip(total, applied, strict=True)]


@dataclass(frozen=True)
class Kept:
    """One kept answer: the prompt's sample, the student's target text and the answer's reward."""

    sample: Sample
    target: str
    reward: float


@dataclass(frozen=True)
class FilterResult:
    kept: list[Kept]
    rewards: list[float]  # every sample's reward, kept or not
    parsed: int  # answers that parsed

    def metrics(self, prompts: int) -> dict[str, float]:
        """The stage's report: counts, kept fraction and the mean reward of kept against all samples."""
        n, k = len(self.rewards), len(self.kept)
        mean = lambda xs: sum(xs) / len(xs) if xs else float("nan")  # noqa: E731
        return {
            "prompts": float(prompts),
            "samples": float(n),
            "parsed_fraction": self.parsed / n if n else float("nan"),
            "kept": float(k),
            "kept_fraction": k / n if n else float("nan"),
            "prompts_with_kept": float(len({x.sample.sample_id for x in self.kept})),
            "reward_mean_all": mean(self.rewards),
            "reward_mean_kept": mean([x.reward for x in self.kept]),
        }


def rejection_filter(
    samples: Sequence[Sample], texts: Sequence[str], rewards: Sequence[float], threshold: float, mode: str
) -> FilterResult:
    """The answers ``texts[i]`` (to prompt ``samples[i]``, reward ``rewards[i]``) that parse and reach
    ``threshold`` (inclusive); in ``mode`` fast the kept target has its think sections emptied, in detailed it is
    the answer whole (stripped of surrounding whitespace)."""
    if not len(samples) == len(texts) == len(rewards):
        raise ValueError(f"{len(samples)} samples, {len(texts)} answers and {len(rewards)} rewards")
    if mode not in ("fast", "detailed"):
        raise ValueError(f"mode must be fast or detailed, got {mode!r}")
    kept, parsed = [], 0
    for s, text, r in zip(samples, texts, rewards, strict=True):
        ok = bool(parse(text, len(s.future)))
        parsed += ok
        if ok and r >= threshold:
            target = empty_thinks(text.strip()) if mode == "fast" else text.strip()
            kept.append(Kept(s, target, float(r)))
    return FilterResult(kept, [float(r) for r in rewards], parsed)


def distill_mode(teacher: str | Path, student_mode: str, key: str) -> str:
    """The mode the teacher folder answers in (its recorded mode); a student mode it cannot give is refused.

    A fast student can learn from either teacher (think sections emptied); a detailed student needs a detailed
    teacher, whose answers carry the reasoning. The error names ``key`` (the stage item), the teacher's record and
    the key that chose the teacher's mode.
    """
    teacher = Path(teacher)
    record = read_trained_mode(teacher)
    mode = resolve_mode(teacher, "auto", key, default=student_mode)
    if student_mode == "detailed" and mode != "detailed":
        how = f"{record.key}, {record.file}" if record else "no p3_mode.json"
        raise ModeMismatchError(
            f"{key} is 'detailed', but the teacher {teacher}/ answers in fast mode ({how}): a detailed student "
            f"needs the teacher's reasoning: set sft.mode: detailed (grpo.mode: auto follows it), or leave detailed "
            f"out of distill.modes"
        )
    return mode


def repeat(samples: Sequence[Sample], k: int) -> list[Sample]:
    """Each sample ``k`` times in a row (the K draws of one prompt side by side)."""
    return [s for s in samples for _ in range(k)]


def rows_of(samples: Sequence[Sample]) -> list[dict[str, Any]]:
    """The Sample columns the rewards read (TRL passes the same from the dataset)."""
    return [s.to_row() for s in samples]
