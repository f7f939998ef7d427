"""The teacher interface of P3-CoT synthesis and the offline ``template`` teacher.

A teacher answers the two chained stages for a batch of samples:

* ``perception(samples, attempt)`` -> one response per sample, ``<think>..</think><answer>..</answer>``;
* ``prediction_planning(samples, perceived, attempt)`` -> one response per sample with the four stage-2 tags,
  given for each sample only what its perception stage produced (:class:`Perceived`: reasoning + objects).

``attempt`` (0, 1, ...) distinguishes regenerations (a sampling teacher draws again; the template picks other
phrasings). A response is a :class:`StageOutput`: the text or an error, token counts, latency, cache hit.

The **template** teacher writes the reasoning from the labels, deterministically (seeded by sample id and attempt):
per object its box size, centre and image region, distance; per object a justification of its action; for the
ego the displacement per 0.5 s from the speed, the average speed over the history, the per-step displacements and
the lateral offset of the plan. It mentions only the objects perception produced, so it passes verification.

Example:
    >>> from autodrive_p3.types import KeyObject, Sample
    >>> s = Sample(sample_id="a", source="nuscenes", split="train", scene="s", frames=("f.jpg",),
    ...            image_size=(448, 252), speed=4.0, history=[(0, -12 + 2 * k) for k in range(6)],
    ...            command="straight", future=[(0, 2 * k) for k in range(1, 7)],
    ...            key_objects=[KeyObject("car", (200, 100, 260, 150), "stop", 14.0)])
    >>> out = TemplateTeacher().perception([s], attempt=0)[0]
    >>> out.text.startswith("<think>") and "[200.0, 100.0, 260.0, 150.0]" in out.text
    True
"""

from __future__ import annotations

import hashlib
import json
import math
import random
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from autodrive_p3.answer import PerceivedObject
from autodrive_p3.data.cot.prompts import perception_answer, planning_answer, prediction_answer
from autodrive_p3.types import STEP_S, Sample


@dataclass(frozen=True)
class StageOutput:
    """One teacher response: ``text`` (None when the request failed, then ``error`` says why)."""

    text: str | None
    error: str | None = None
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0
    cached: bool = False


@dataclass(frozen=True)
class Perceived:
    """What a sample's perception stage produced: its reasoning and its objects (all stage 2 may use)."""

    think: str
    answer: str
    objects: tuple[PerceivedObject, ...]


class Teacher(Protocol):
    name: str

    def perception(self, samples: Sequence[Sample], attempt: int) -> list[StageOutput]: ...

    def prediction_planning(
        self, samples: Sequence[Sample], perceived: Sequence[Perceived], attempt: int
    ) -> list[StageOutput]: ...


def _rng(sample: Sample, stage: str, attempt: int) -> random.Random:
    digest = hashlib.sha256(f"{sample.sample_id}|{stage}|{attempt}".encode()).digest()
    return random.Random(int.from_bytes(digest[:8], "big"))


def _f(v: float) -> str:
    """A number as the reasoning writes it: at most 2 decimals, no trailing zeros, no negative zero."""
    if abs(v) >= 1e6:
        return f"{v:.3g}"
    text = f"{v:.2f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _box(b: Sequence[float]) -> str:
    return json.dumps([round(float(c), 2) for c in b])


_ORDINALS = ("First", "Second", "Third", "Fourth", "Fifth", "Sixth", "Seventh", "Eighth")
_ACTION_WHY = {
    "stop": (
        "it is standing still or braking, so over the next 3 seconds it should stay where it is",
        "oh, I see it is not moving much; it will most likely remain stopped",
    ),
    "straight": (
        "it keeps its heading along its lane, so it will continue straight",
        "its motion is aligned with the road, let me think... it should go straight on",
    ),
    "left": (
        "its heading is turning towards the left, so it will move to the left",
        "it is drifting to its left side, which means a left manoeuvre",
    ),
    "right": (
        "its heading is turning towards the right, so it will move to the right",
        "it is drifting to its right side, which means a right manoeuvre",
    ),
}


class TemplateTeacher:
    """Offline, deterministic teacher: three-stage reasoning written from the labels."""

    name = "template"

    def perception(self, samples: Sequence[Sample], attempt: int) -> list[StageOutput]:
        return [StageOutput(self._perception(s, attempt)) for s in samples]

    def prediction_planning(
        self, samples: Sequence[Sample], perceived: Sequence[Perceived], attempt: int
    ) -> list[StageOutput]:
        return [StageOutput(self._stage2(s, p, attempt)) for s, p in zip(samples, perceived, strict=True)]

    # -- perception ----------------------------------------------------------------------------------------------

    def _perception(self, s: Sample, attempt: int) -> str:
        rng = _rng(s, "perception", attempt)
        w, h = s.image_size
        lines = [
            rng.choice(
                (
                    f"Let me look at the final frame ({w}x{h} pixels) for the key object categories.",
                    f"Let me think. The final frame is {w}x{h} pixels; I scan it for key objects.",
                )
            )
        ]
        objs = s.key_objects
        if not objs:
            lines.append("Oh, I see no key object that matters for the ego vehicle's path in this frame.")
        else:
            lines.append(f"I count {len(objs)} key object{'s' if len(objs) > 1 else ''}.")
        for k, o in enumerate(objs):
            x1, y1, x2, y2 = o.bbox_2d
            bw, bh, cx, cy = x2 - x1, y2 - y1, (x1 + x2) / 2, (y1 + y2) / 2
            region = "left" if cx < w / 3 else "right" if cx > 2 * w / 3 else "central"
            ordinal = _ORDINALS[k] if k < len(_ORDINALS) else f"Object {k + 1}"
            text = (
                f"{ordinal}, a {o.label} at {_box(o.bbox_2d)}: width {_f(x2)} - {_f(x1)} = {_f(bw)} px, height "
                f"{_f(y2)} - {_f(y1)} = {_f(bh)} px, centre (({_f(x1)} + {_f(x2)}) / 2, ({_f(y1)} + {_f(y2)}) / 2) = "
                f"({_f(cx)}, {_f(cy)}), in the {region} part of the image"
            )
            if math.isfinite(o.distance):
                text += rng.choice((f", about {_f(o.distance)} m away", f"; it is roughly {_f(o.distance)} m from us"))
            lines.append(text + ".")
        body = " ".join(lines)
        return f"<think>{body}</think>\n<answer>{perception_answer(s)}</answer>"

    # -- prediction and planning ---------------------------------------------------------------------------------

    def _stage2(self, s: Sample, p: Perceived, attempt: int) -> str:
        rng = _rng(s, "stage2", attempt)
        horizon = len(s.future) * STEP_S
        pred = [f"Let me think about how each key object moves in the next {_f(horizon)} seconds."]
        if not p.objects:
            pred = ["There are no key objects, so there is nothing to predict and the road ahead is free."]
        # The labelled actions, in the perceived objects' order (perception was verified one to one).
        actions = {tuple(o.bbox_2d): o.action for o in s.key_objects}
        for obj in p.objects:
            action = actions.get(tuple(obj.bbox_2d)) or _nearest_action(obj, s)
            why = rng.choice(_ACTION_WHY[action])
            pred.append(f"The {obj.label} at {_box(obj.bbox_2d)}: {why}. Action: {action}.")
        plan = self._planning(s, p, rng)
        return (
            f"<think_prediction>{' '.join(pred)}</think_prediction>\n"
            f"<answer_prediction>{prediction_answer(s)}</answer_prediction>\n"
            f"<think_planning>{plan}</think_planning>\n"
            f"<answer_planning>{planning_answer(s)}</answer_planning>"
        )

    def _planning(self, s: Sample, p: Perceived, rng: random.Random) -> str:
        v = s.speed
        lines = [
            rng.choice(
                (
                    f"The current speed is {_f(v)} m/s, so in 0.5 s the ego covers about {_f(v)} x 0.5 = "
                    f"{_f(v * STEP_S)} m.",
                    f"Let me think: at {_f(v)} m/s the ego moves {_f(v * STEP_S)} m every 0.5 s.",
                )
            )
        ]
        if s.history:
            x0, y0 = s.history[0]
            dist = math.hypot(x0, y0)
            span = len(s.history) * STEP_S
            lines.append(
                f"Over the last {_f(span)} s it moved from ({_f(x0)}, {_f(y0)}) to (0, 0), i.e. "
                f"sqrt({_f(x0)}^2 + {_f(y0)}^2) = {_f(dist)} m, an average of {_f(dist / span)} m/s."
            )
        steps, prev = [], (0.0, 0.0)
        for x, y in s.future:
            steps.append(math.hypot(x - prev[0], y - prev[1]))
            prev = (x, y)
        lines.append(
            "Per 0.5 s the planned displacements are "
            + ", ".join(f"{_f(d)}" for d in steps)
            + f" m, i.e. {_f(2 * steps[0])} m/s at first and {_f(2 * steps[-1])} m/s at the end."
        )
        x_end, y_end = s.future[-1]
        total = sum(steps)
        if total < 1.0:
            lines.append(f"The plan covers only {_f(total)} m in total, so the ego stays (almost) stopped.")
        elif x_end > 2.0:
            lines.append(f"The last point has x = {_f(x_end)} m > 0, so the ego turns right while going forward.")
        elif x_end < -2.0:
            lines.append(f"The last point has x = {_f(x_end)} m < 0, so the ego turns left while going forward.")
        else:
            lines.append(
                f"The last point has |x| = {_f(abs(x_end))} m and y = {_f(y_end)} m, so the ego goes straight."
            )
        lines.append(f"The driving command is {s.command}.")
        if p.objects:
            names = sorted({o.label for o in p.objects})
            lines.append(f"The plan keeps a safe distance from the predicted {', '.join(names)} motion.")
        points = ", ".join(f"[{_f(x)}, {_f(y)}]" for x, y in s.future)
        lines.append(f"So the trajectory is [{points}].")
        return " ".join(lines)


def _nearest_action(obj: PerceivedObject, s: Sample) -> str:
    """The label action of the key object whose box is closest to ``obj`` (a teacher's box may be rounded)."""
    best = min(s.key_objects, key=lambda o: sum(abs(a - b) for a, b in zip(o.bbox_2d, obj.bbox_2d, strict=True)))
    return best.action
