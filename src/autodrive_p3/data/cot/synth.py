"""P3-CoT synthesis: run a teacher stage by stage, verify, regenerate failures, report.

For each sample: the perception stage is asked (attempt 0, 1, ... up to ``max_attempts``) until its response
passes :func:`.verify.check_perception`; then the prediction + planning stage, fed only with that perception
result, until the assembled six-tag chain passes :func:`.verify.check_chain`. A sample whose stage still fails
after ``max_attempts`` is dropped and counted under its last failure reason. Kept samples get their three think
sections filled (the answers stay the labels).

Example:
    >>> from autodrive_p3.data.cot.teacher import TemplateTeacher
    >>> from autodrive_p3.types import KeyObject, Sample
    >>> s = Sample(sample_id="a", source="nuscenes", split="train", scene="s", frames=("f.jpg",),
    ...            image_size=(448, 252), speed=4.0, history=[(0, -12 + 2 * k) for k in range(6)],
    ...            command="straight", future=[(0, 2 * k) for k in range(1, 7)],
    ...            key_objects=[KeyObject("car", (200, 100, 260, 150), "stop", 14.0)])
    >>> result = synthesize([s], TemplateTeacher(), CotChecks())
    >>> len(result.kept), result.report["pass_rate"], result.kept[0].think_planning[:24]
    (1, 1.0, 'The current speed is 4 m')
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from autodrive_p3.data.cot.teacher import Perceived, StageOutput, Teacher
from autodrive_p3.data.cot.verify import assemble, check_chain, check_perception
from autodrive_p3.types import Sample


@dataclass(frozen=True)
class CotChecks:
    """Verification tolerances and the regeneration budget."""

    iou_threshold: float = 0.5
    trajectory_tol_m: float = 0.1
    max_attempts: int = 3


@dataclass
class CotResult:
    kept: list[Sample]
    dropped: dict[str, str]  # sample_id -> final failure reason
    report: dict[str, Any] = field(default_factory=dict)


def synthesize(samples: Sequence[Sample], teacher: Teacher, checks: CotChecks) -> CotResult:
    """Chains of thought for ``samples`` from ``teacher``, verified; see the module docstring."""
    attempts_failed: Counter[str] = Counter()
    first_try: Counter[str] = Counter()
    tokens = {"prompt_tokens": 0, "completion_tokens": 0, "cached_responses": 0, "responses": 0}
    dropped: dict[str, str] = {}

    def account(out: StageOutput) -> None:
        tokens["prompt_tokens"] += out.prompt_tokens
        tokens["completion_tokens"] += out.completion_tokens
        tokens["cached_responses"] += int(out.cached)
        tokens["responses"] += 1

    def with_retries(pending: list[Sample], call, judge, first_try_of) -> dict[str, Any]:
        """Ask ``call(pending, attempt)`` again for the samples that fail, up to ``checks.max_attempts`` times.

        ``judge(sample, text)`` -> (reason or None, result); a teacher error is the reason ``teacher:<error>``.
        ``first_try_of(reason)`` counts the first attempt. Returns {sample_id: result} of the samples that pass;
        the others go to ``dropped`` with their last reason.
        """
        passed: dict[str, Any] = {}
        last_reason: dict[str, str] = {}
        for attempt in range(checks.max_attempts):
            if not pending:
                break
            retry = []
            for s, out in zip(pending, call(pending, attempt), strict=True):
                account(out)
                reason, result = (f"teacher:{out.error}", None) if out.text is None else judge(s, out.text)
                if attempt == 0:
                    first_try_of(reason)
                if reason is None:
                    passed[s.sample_id] = result
                else:
                    attempts_failed[reason] += 1
                    last_reason[s.sample_id] = reason
                    retry.append(s)
            pending = retry
        dropped.update({s.sample_id: last_reason[s.sample_id] for s in pending})
        return passed

    # Stage 1: perception.
    def first_perception(reason: str | None) -> None:
        first_try["perception_pass" if reason is None else "perception_fail"] += 1

    perceived: dict[str, Perceived] = with_retries(
        list(samples),
        teacher.perception,
        lambda s, text: check_perception(text, s, checks.iou_threshold),
        first_perception,
    )

    # Stage 2: prediction + planning, fed only with the perception result.
    def prediction_planning(pending: list[Sample], attempt: int) -> list[StageOutput]:
        return teacher.prediction_planning(pending, [perceived[s.sample_id] for s in pending], attempt)

    def judge_chain(s: Sample, text: str) -> tuple[str | None, Sample | None]:
        p = perceived[s.sample_id]
        reason, answer = check_chain(assemble(p.think, p.answer, text), s, p.objects, checks.iou_threshold,
                                     checks.trajectory_tol_m)  # fmt: skip
        if reason is not None:
            return reason, None
        return None, dataclasses.replace(
            s, think_perception=p.think, think_prediction=answer.think_prediction, think_planning=answer.think_planning
        )

    def first_chain(reason: str | None) -> None:
        stage = (reason or "").split(":")[0]
        first_try["prediction_pass" if stage not in ("prediction", "format", "teacher") else "prediction_fail"] += 1
        first_try["planning_pass" if reason is None else "planning_fail"] += 1

    kept: dict[str, Sample] = with_retries(
        [s for s in samples if s.sample_id in perceived], prediction_planning, judge_chain, first_chain
    )

    ordered = [kept[s.sample_id] for s in samples if s.sample_id in kept]
    return CotResult(ordered, dropped, _report(samples, ordered, dropped, attempts_failed, first_try, tokens))


def _report(samples, kept, dropped, attempts_failed, first_try, tokens) -> dict[str, Any]:
    n = len(samples)

    def rate(stage: str) -> float:
        total = first_try[f"{stage}_pass"] + first_try[f"{stage}_fail"]
        return first_try[f"{stage}_pass"] / total if total else 0.0

    report: dict[str, Any] = {
        "samples": n,
        "kept": len(kept),
        "dropped": len(dropped),
        "pass_rate": len(kept) / n if n else 0.0,
        # First-attempt pass rates: perception over all samples, prediction / planning over those that reached
        # stage 2 (planning = the whole chain passes).
        "first_try_pass_rate": {s: rate(s) for s in ("perception", "prediction", "planning")},
        "dropped_by_reason": dict(sorted(Counter(dropped.values()).items())),
        "failed_attempts_by_reason": dict(sorted(attempts_failed.items())),
        **tokens,
    }
    for section in ("think_perception", "think_prediction", "think_planning"):
        lengths = np.array([len(getattr(s, section)) for s in kept], dtype=float)
        report[f"{section}_chars"] = (
            {"mean": float(lengths.mean()), "p50": float(np.median(lengths)), "p95": float(np.percentile(lengths, 95)),
             "max": float(lengths.max())}
            if len(lengths) else {"mean": 0.0, "p50": 0.0, "p95": 0.0, "max": 0.0}
        )  # fmt: skip
    return report


def fast_view(samples: Sequence[Sample]) -> list[Sample]:
    """The same samples with empty think sections (the fast mode's training targets)."""
    return [dataclasses.replace(s, think_perception="", think_prediction="", think_planning="") for s in samples]
