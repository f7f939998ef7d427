"""Rule-based verification of teacher chains (the paper's filter), built on the one parser.

A chain passes when:

* **format**: stage 1 is exactly ``<think>..</think><answer>..</answer>``; the assembled six-tag text parses with
  :func:`autodrive_p3.answer.parse` (the required waypoint count) and every think section is non-empty;
* **perception**: the answer boxes match the labelled key objects one to one (Hungarian, IoU >= threshold, no
  extra, none missing) with the same labels;
* **prediction**: the same one-to-one match for ``answer_prediction`` with the same actions (case-insensitive);
* **planning**: every waypoint within ``trajectory_tol_m`` of the labelled future (x, y);
* **grounding**: the prediction and planning reasoning mention only objects the perception stage produced: any
  class word (car, buses, pedestrians, ...) must be a class of a perceived object, and any 4-number box literal
  ``[x1, y1, x2, y2]`` must match a perceived box (IoU >= threshold).

Each check returns a failure reason (``"<stage>:<what>"``) or None.

Example:
    >>> split_stage1("<think>two cars</think>\\n<answer>[]</answer>")
    ('two cars', '[]')
    >>> split_stage1("two cars") is None
    True
    >>> mentioned_classes("The buses and a pedestrian ahead; no bicycles.")
    ['bicycle', 'bus', 'pedestrian']
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from autodrive_p3.answer import P3Answer, ParseFailure, PerceivedObject, parse, parse_section
from autodrive_p3.boxes import iou_matrix, match
from autodrive_p3.data.cot.teacher import Perceived
from autodrive_p3.types import CLASSES, Sample

_STAGE1_RE = re.compile(r"\A\s*<think>(.*?)</think>\s*<answer>(.*?)</answer>\s*\Z", re.DOTALL)
_PLURAL = {"bus": "buses"}
_CLASS_RE = re.compile(
    r"\b("
    + "|".join(sorted({w for c in CLASSES for w in (c, _PLURAL.get(c, c + "s"))}, key=len, reverse=True))
    + r")\b",
    re.IGNORECASE,
)
_WORD_CLASS = {w: c for c in CLASSES for w in (c, _PLURAL.get(c, c + "s"))}
_NUM = r"-?\d+(?:\.\d+)?"
_BOX_RE = re.compile(rf"\[\s*({_NUM})\s*,\s*({_NUM})\s*,\s*({_NUM})\s*,\s*({_NUM})\s*\]")


def split_stage1(text: str) -> tuple[str, str] | None:
    """(think, answer) of a perception-stage response, or None if it is not exactly the two tags."""
    m = _STAGE1_RE.match(text)
    return None if m is None else (m.group(1).strip(), m.group(2).strip())


def assemble(perception_think: str, perception_answer: str, stage2: str) -> str:
    """The six-tag chain from the two stage outputs."""
    return (
        f"<think_perception>{perception_think}</think_perception>\n"
        f"<answer_perception>{perception_answer}</answer_perception>\n{stage2.strip()}"
    )


def mentioned_classes(text: str) -> list[str]:
    """Sorted classes named in ``text`` (singular or plural, case-insensitive)."""
    return sorted({_WORD_CLASS[m.group(1).lower()] for m in _CLASS_RE.finditer(text)})


def mentioned_boxes(text: str) -> list[tuple[float, float, float, float]]:
    return [tuple(float(g) for g in m.groups()) for m in _BOX_RE.finditer(text)]  # type: ignore[misc]


def _one_to_one(pred: Sequence[Sequence[float]], gt: Sequence[Sequence[float]], thr: float):
    """Matched index pairs if every box on both sides is matched at IoU >= thr, else None."""
    if len(pred) != len(gt):
        return None
    if not gt:
        return []
    rows, cols, _ = match(pred, gt, thr)
    return list(zip(rows.tolist(), cols.tolist(), strict=True)) if len(rows) == len(gt) else None


def check_perception(stage1: str, sample: Sample, iou_threshold: float) -> tuple[str | None, Perceived | None]:
    """(failure reason or None, what the perception stage produced) of a perception-stage response."""
    parts = split_stage1(stage1)
    if parts is None:
        return "perception:format", None
    think, answer_text = parts
    if not think:
        return "perception:empty_think", None
    parsed = parse_section("answer_perception", answer_text)
    if isinstance(parsed, ParseFailure):
        return f"perception:{parsed.reason}", None
    gt = sample.key_objects
    pairs = _one_to_one([o.bbox_2d for o in parsed], [o.bbox_2d for o in gt], iou_threshold)
    if pairs is None:
        return "perception:boxes", None
    if any(parsed[i].label.strip().lower() != gt[j].label for i, j in pairs):
        return "perception:labels", None
    return None, Perceived(think, answer_text, tuple(parsed))


def check_chain(
    chain: str,
    sample: Sample,
    perceived: Sequence[PerceivedObject],
    iou_threshold: float,
    trajectory_tol_m: float,
) -> tuple[str | None, P3Answer | None]:
    """(failure reason or None, parsed answer) of the assembled six-tag chain (stage 2 checked)."""
    answer = parse(chain, len(sample.future))
    if not answer.ok:
        return f"format:{answer.reason}", None
    if not (answer.think_prediction and answer.think_planning):
        return "format:empty_think", None
    gt = sample.key_objects
    pairs = _one_to_one([o.bbox_2d for o in answer.prediction], [o.bbox_2d for o in gt], iou_threshold)
    if pairs is None:
        return "prediction:boxes", answer
    if any(answer.prediction[i].action.strip().lower() != gt[j].action for i, j in pairs):
        return "prediction:actions", answer
    plan = np.asarray([p[:2] for p in answer.planning])
    if np.hypot(*(plan - np.asarray(sample.future)).T).max() > trajectory_tol_m:
        return "planning:trajectory", answer
    perceived_classes = {o.label.strip().lower() for o in perceived}
    reasoning = f"{answer.think_prediction}\n{answer.think_planning}"
    if any(c not in perceived_classes for c in mentioned_classes(reasoning)):
        return "grounding:class", answer
    boxes = mentioned_boxes(reasoning)
    if boxes and (
        not perceived or (iou_matrix(boxes, [o.bbox_2d for o in perceived]).max(axis=1) < iou_threshold).any()
    ):
        return "grounding:box", answer
    return None, answer
