"""The one parser of the P3 output format, shared by the rewards, CoT verification and evaluation.

The format (DESIGN.md, the paper's P3-CoT): six tags, each exactly once, in this order, nothing but whitespace
around them::

    <think_perception>..</think_perception>
    <answer_perception>[{"bbox_2d": [x1, y1, x2, y2], "label": "car"}, ...]</answer_perception>
    <think_prediction>..</think_prediction>
    <answer_prediction>[{"bbox_2d": [x1, y1, x2, y2], "action": "stop"}, ...]</answer_prediction>
    <think_planning>..</think_planning>
    <answer_planning>[[x, y], ...]</answer_planning>

Think sections are free text (fast mode: empty). Answer sections are JSON, optionally wrapped in a Markdown
```` ```json ```` fence and surrounded by whitespace. ``answer_planning`` holds waypoints in the answer frame
(x right, y forward, metres): ``[x, y]`` or ``[x, y, heading]`` (NAVSIM), all points of one width.

:func:`parse` returns a :class:`P3Answer` or a :class:`ParseFailure` naming the reason and the tag; it never
raises on model text. A failure still carries the answer sections that did parse (``sections``), so a reward run
without the hard format gate can score a well-formed section of an otherwise malformed answer.

What the parser does **not** judge (the rewards do): whether a box is valid (x2 > x1, y2 > y1; an invalid box
parses and simply never matches), whether labels / actions are in the vocabulary (compared case-insensitively).

Example:
    >>> text = ('<think_perception></think_perception><answer_perception>[{"bbox_2d": [1, 2, 30, 40], '
    ...         '"label": "car"}]</answer_perception><think_prediction></think_prediction><answer_prediction>'
    ...         '[{"bbox_2d": [1, 2, 30, 40], "action": "stop"}]</answer_prediction><think_planning>'
    ...         '</think_planning><answer_planning>```json\\n[[0, 1.5], [0.1, 3]]\\n```</answer_planning>')
    >>> a = parse(text)
    >>> a.planning, a.perception[0].label, a.is_fast
    (((0.0, 1.5), (0.1, 3.0)), 'car', True)
    >>> parse(text, n_waypoints=6).reason
    'waypoint_count'
    >>> parse("I would drive straight.").reason
    'missing_tag'

The renderer of a labelled sample (:func:`target_text`: SFT targets, CoT synthesis, the GT baseline) is at the end
of this module, so the format is written and read in one place.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    from autodrive_p3.types import Sample

TAGS = (
    "think_perception",
    "answer_perception",
    "think_prediction",
    "answer_prediction",
    "think_planning",
    "answer_planning",
)
ANSWER_TAGS = ("answer_perception", "answer_prediction", "answer_planning")

FailureReason = Literal[
    "not_text",  # the completion is not a string (or a chat message without text)
    "missing_tag",  # an opening or closing tag is absent
    "duplicate_tag",  # a tag occurs more than once
    "tag_order",  # tags are not in the required order, or sections overlap / nest
    "extra_text",  # non-whitespace text outside the six sections
    "bad_json",  # an answer section is not valid JSON
    "bad_schema",  # valid JSON of the wrong shape / types, or a non-finite number
    "waypoint_count",  # answer_planning has another number of waypoints than required
    "too_long",  # the completion is longer than MAX_CHARS (bounded parse time)
    "absurd_value",  # a waypoint coordinate beyond MAX_COORD_M metres (no planner drives 10 km in 4 s)
]

# Bounds on model text: a completion is parsed in bounded time and never raises. A P3 answer is a few hundred
# tokens; 64 k characters is well above any real one (the generation budget is far smaller) and parses in ms.
MAX_CHARS = 65_536
# Waypoints beyond 10 km of the ego in a 3-4 s horizon are no plan; scorers (L2, PDMS) reject them too.
MAX_COORD_M = 1e4
MAX_PIXEL = 1e6  # box coordinates (pixels of a frame a few hundred wide)

_TAG_RE = re.compile(r"<(/?)(" + "|".join(TAGS) + r")>")
_FENCE_RE = re.compile(r"\A```[A-Za-z]*\s*\n?(.*?)\n?\s*```\Z", re.DOTALL)


@dataclass(frozen=True)
class PerceivedObject:
    """One ``answer_perception`` item: 2D box (pixels of the model-input frame) and class label."""

    bbox_2d: tuple[float, float, float, float]
    label: str


@dataclass(frozen=True)
class PredictedObject:
    """One ``answer_prediction`` item: 2D box and future action."""

    bbox_2d: tuple[float, float, float, float]
    action: str


@dataclass(frozen=True)
class P3Answer:
    """A well-formed P3 answer. ``planning``: float[T, 2 | 3] (x right, y forward, m[, heading rad])."""

    think_perception: str
    perception: tuple[PerceivedObject, ...]
    think_prediction: str
    prediction: tuple[PredictedObject, ...]
    think_planning: str
    planning: tuple[tuple[float, ...], ...]
    ok: Literal[True] = True

    @property
    def is_fast(self) -> bool:
        """Fast mode: every think section is empty (after stripping whitespace)."""
        return not (self.think_perception or self.think_prediction or self.think_planning)


@dataclass(frozen=True)
class ParseFailure:
    """Why a completion is not a well-formed P3 answer; falsy. ``sections``: answer tag -> parsed value."""

    reason: FailureReason
    detail: str
    tag: str | None = None
    sections: dict[str, Any] = field(default_factory=dict, hash=False, compare=False)
    ok: Literal[False] = False

    def __bool__(self) -> bool:
        return False


def completion_text(completion: Any) -> str | None:
    """The text of a TRL completion: a plain string, or the conversational ``[{"role", "content"}, ...]`` form.

    Conversational content may be a string or a list of parts (``{"type": "text", "text": ...}``); the text of
    the last assistant message is used. Returns None when there is no text.

    >>> completion_text([{"role": "assistant", "content": [{"type": "text", "text": "hi"}]}])
    'hi'
    """
    if isinstance(completion, str):
        return completion
    if isinstance(completion, dict):
        completion = [completion]
    if isinstance(completion, list | tuple) and completion:
        msgs = [m for m in completion if isinstance(m, dict)]
        assistant = [m for m in msgs if m.get("role", "assistant") == "assistant"] or msgs
        if not assistant:
            return None
        content = assistant[-1].get("content")
        if isinstance(content, str):
            return content
        if isinstance(content, list):
            # Only string texts count: a part's text may be None or a list (HF datasets fill absent keys).
            parts = [
                p.get("text")
                for p in content
                if isinstance(p, dict) and p.get("type", "text") == "text" and isinstance(p.get("text"), str)
            ]
            return "".join(parts) if parts else None
    return None


def parse(completion: Any, n_waypoints: int | None = None) -> P3Answer | ParseFailure:
    """Parse one completion (string or TRL conversational form). ``n_waypoints``: required count, or None."""
    text = completion_text(completion)
    if text is None:
        return ParseFailure("not_text", f"expected a string or chat messages, got {type(completion).__name__}")
    if len(text) > MAX_CHARS:  # checked before the cache: a 3 MB string is neither parsed nor kept
        return ParseFailure("too_long", f"{len(text)} characters, the limit is {MAX_CHARS}")
    return _parse_text(text, n_waypoints)


def thinks(completion: Any, n_waypoints: int | None = None) -> bool | None:
    """Whether a completion reasons: True when it parses and a think section holds text (a detailed answer), False
    for a fast one (every think section empty), None when it does not parse (it chose neither format).

    In adaptive mode this is the model's choice: its first answer token either closes ``<think_perception>`` (fast)
    or starts the reasoning. An answer that reasons in a later section only counts as reasoning too (it pays the
    tokens).

    >>> fast = render(P3Answer("", (), "", (), "", ((0.0, 1.0),)))
    >>> thinks(fast), thinks(fast.replace("<think_planning>", "<think_planning>keep lane")), thinks("no tags")
    (False, True, None)
    """
    a = parse(completion, n_waypoints)
    return None if not a.ok else not a.is_fast


@lru_cache(maxsize=16384)
def _parse_text(text: str, n_waypoints: int | None) -> P3Answer | ParseFailure:
    # Cached: the four rewards of one GRPO step parse the same completions; results are immutable.
    spans, failure = _locate(text)
    if failure is not None:
        return failure
    raw = {tag: text[a:b] for tag, (a, b) in spans.items()}
    sections: dict[str, Any] = {}
    first_error: ParseFailure | None = None
    for tag in ANSWER_TAGS:
        value = parse_section(tag, raw[tag], n_waypoints)
        if not isinstance(value, ParseFailure):
            sections[tag] = value
        elif first_error is None:
            first_error = value
    if first_error is not None:
        return ParseFailure(first_error.reason, first_error.detail, first_error.tag, sections)
    return P3Answer(
        think_perception=raw["think_perception"].strip(),
        perception=sections["answer_perception"],
        think_prediction=raw["think_prediction"].strip(),
        prediction=sections["answer_prediction"],
        think_planning=raw["think_planning"].strip(),
        planning=sections["answer_planning"],
    )


def parse_section(tag: str, body: str, n_waypoints: int | None = None) -> Any:
    """The typed value of one answer section's text (between its tags), or a :class:`ParseFailure`.

    >>> parse_section("answer_perception", '[{"bbox_2d": [0, 0, 4, 4], "label": "bus"}]')
    (PerceivedObject(bbox_2d=(0.0, 0.0, 4.0, 4.0), label='bus'),)
    """
    convert = {"answer_perception": _perception, "answer_prediction": _prediction, "answer_planning": _planning}[tag]
    value = _json(body)
    if isinstance(value, ParseFailure):
        return ParseFailure(value.reason, value.detail, tag)
    try:
        value = convert(value)
    except _SchemaError as e:
        return ParseFailure("absurd_value" if isinstance(e, _AbsurdError) else "bad_schema", str(e), tag)
    if tag == "answer_planning" and n_waypoints is not None and len(value) != n_waypoints:
        return ParseFailure("waypoint_count", f"expected {n_waypoints} waypoints, got {len(value)}", tag)
    return value


def _locate(text: str) -> tuple[dict[str, tuple[int, int]], ParseFailure | None]:
    """Content spans of the six sections, or the structural failure."""
    tokens = [(m.group(2), m.group(1) == "/", m.start(), m.end()) for m in _TAG_RE.finditer(text)]
    seen: dict[tuple[str, bool], int] = {}
    for name, closing, _, _ in tokens:
        seen[(name, closing)] = seen.get((name, closing), 0) + 1
    for name in TAGS:
        for closing in (False, True):
            count = seen.get((name, closing), 0)
            mark = f"</{name}>" if closing else f"<{name}>"
            if count == 0:
                return {}, ParseFailure("missing_tag", f"{mark} not found", name)
            if count > 1:
                return {}, ParseFailure("duplicate_tag", f"{mark} occurs {count} times", name)
    expected = [(name, closing) for name in TAGS for closing in (False, True)]
    actual = [(name, closing) for name, closing, _, _ in tokens]
    if actual != expected:
        i = next(i for i, (a, e) in enumerate(zip(actual, expected, strict=True)) if a != e)
        got = f"</{actual[i][0]}>" if actual[i][1] else f"<{actual[i][0]}>"
        want = f"</{expected[i][0]}>" if expected[i][1] else f"<{expected[i][0]}>"
        return {}, ParseFailure("tag_order", f"expected {want}, found {got}", actual[i][0])
    spans = {}
    outside = [text[: tokens[0][2]], text[tokens[-1][3] :]]
    for k, name in enumerate(TAGS):
        open_tok, close_tok = tokens[2 * k], tokens[2 * k + 1]
        spans[name] = (open_tok[3], close_tok[2])
        if k + 1 < len(TAGS):
            outside.append(text[close_tok[3] : tokens[2 * k + 2][2]])
    for chunk in outside:
        if chunk.strip():
            snippet = chunk.strip()[:40]
            return {}, ParseFailure("extra_text", f"text outside the tags: {snippet!r}")
    return spans, None


def render(answer: P3Answer) -> str:
    """The six-tag text of ``answer`` (the inverse of :func:`parse`; used by CoT synthesis and tests).

    >>> a = P3Answer("", (), "", (), "keep lane", ((0.0, 1.0),))
    >>> parse(render(a)) == a
    True
    """
    perception = [{"bbox_2d": list(o.bbox_2d), "label": o.label} for o in answer.perception]
    prediction = [{"bbox_2d": list(o.bbox_2d), "action": o.action} for o in answer.prediction]
    planning = [list(p) for p in answer.planning]
    body = {
        "think_perception": answer.think_perception,
        "answer_perception": json.dumps(perception),
        "think_prediction": answer.think_prediction,
        "answer_prediction": json.dumps(prediction),
        "think_planning": answer.think_planning,
        "answer_planning": json.dumps(planning),
    }
    return "\n".join(f"<{tag}>{body[tag]}</{tag}>" for tag in TAGS)


class _SchemaError(ValueError):
    pass


class _AbsurdError(_SchemaError):
    pass


def _json(raw: str) -> Any:
    body = raw.strip()
    fenced = _FENCE_RE.match(body)
    if fenced:
        body = fenced.group(1).strip()
    if not body:
        return ParseFailure("bad_json", "empty answer section")
    try:
        return json.loads(body)
    except json.JSONDecodeError as e:
        return ParseFailure("bad_json", f"{e.msg} at char {e.pos}")
    except ValueError as e:  # an integer of more than 4300 digits (Python's int-parsing limit)
        return ParseFailure("bad_json", str(e)[:120])
    except RecursionError:
        return ParseFailure("bad_json", "nested too deeply")


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise _SchemaError(f"{where}: expected a number, got {v!r}")
    try:
        f = float(v)
    except OverflowError:  # an int beyond float range
        raise _SchemaError(f"{where}: number out of range ({len(str(v))} digits)") from None
    if not math.isfinite(f):
        raise _SchemaError(f"{where}: non-finite number {v!r}")
    return f


_PLAIN_NUMBERS = frozenset({int, float})


def _floats(v: list, where: str) -> tuple[float, ...]:
    # Fast path (this runs for every number of every completion of a GRPO step): plain ints / floats, finite.
    if set(map(type, v)) <= _PLAIN_NUMBERS:
        try:
            out = tuple(map(float, v))
        except OverflowError:
            out = ()
        if out and all(map(math.isfinite, out)):
            return out
    return tuple(_number(c, where) for c in v)


def _box(v: Any, where: str) -> tuple[float, float, float, float]:
    if not isinstance(v, list) or len(v) != 4:
        raise _SchemaError(f"{where}: expected [x1, y1, x2, y2], got {v!r}"[:160])
    box = _floats(v, where)
    if max(map(abs, box)) > MAX_PIXEL:  # areas of such boxes overflow float64 in the IoU
        raise _AbsurdError(f"{where}: |coordinate| above {MAX_PIXEL:g} px")
    return box  # type: ignore[return-value]


def _objects(value: Any, key: str) -> list[tuple[tuple[float, float, float, float], str]]:
    if not isinstance(value, list):
        raise _SchemaError(f"expected a JSON list of objects, got {type(value).__name__}")
    out = []
    for i, item in enumerate(value):
        if not isinstance(item, dict):
            raise _SchemaError(f"[{i}]: expected an object, got {item!r}")
        if "bbox_2d" not in item or key not in item:
            raise _SchemaError(f"[{i}]: expected keys 'bbox_2d' and {key!r}, got {sorted(item)}")
        if not isinstance(item[key], str):
            raise _SchemaError(f"[{i}].{key}: expected a string, got {item[key]!r}")
        out.append((_box(item["bbox_2d"], f"[{i}].bbox_2d"), item[key]))
    return out


def _perception(value: Any) -> tuple[PerceivedObject, ...]:
    return tuple(PerceivedObject(b, s) for b, s in _objects(value, "label"))


def _prediction(value: Any) -> tuple[PredictedObject, ...]:
    return tuple(PredictedObject(b, s) for b, s in _objects(value, "action"))


def _planning(value: Any) -> tuple[tuple[float, ...], ...]:
    if not isinstance(value, list) or not value:
        raise _SchemaError(f"expected a non-empty list of [x, y] waypoints, got {value!r}"[:120])
    points = []
    for i, p in enumerate(value):
        if not isinstance(p, list) or len(p) not in (2, 3):
            raise _SchemaError(f"[{i}]: expected [x, y] or [x, y, heading], got {p!r}")
        point = _floats(p, f"[{i}]")
        if abs(point[0]) > MAX_COORD_M or abs(point[1]) > MAX_COORD_M:
            raise _AbsurdError(f"[{i}]: |coordinate| above {MAX_COORD_M:g} m: {list(point[:2])}")
        points.append(point)
    if len({len(p) for p in points}) > 1:
        raise _SchemaError("waypoints mix [x, y] and [x, y, heading]")
    return tuple(points)


__all__ = [
    "ANSWER_TAGS",
    "MAX_CHARS",
    "MAX_COORD_M",
    "TAGS",
    "P3Answer",
    "ParseFailure",
    "PerceivedObject",
    "PredictedObject",
    "completion_text",
    "parse",
    "thinks",
    "parse_section",
    "render",
]


# --- The renderer of a labelled sample -------------------------------------------------------------------------

Mode = Literal["detailed", "fast"]
MODES = ("detailed", "fast")  # the two answer formats (target_text)
# The prompt modes: the two formats, and adaptive, where the model chooses per scene whether to reason; its answer
# is one of the two formats (docs/thinking-modes.md "Adaptive mode").
PromptMode = Literal["detailed", "fast", "adaptive"]
PROMPT_MODES = ("detailed", "fast", "adaptive")


def answer_mode(mode: str) -> Mode:
    """The format of a prompt mode's longest answer, which sizes its token budget: adaptive may reason (detailed).

    >>> answer_mode("adaptive"), answer_mode("fast")
    ('detailed', 'fast')
    """
    if mode not in PROMPT_MODES:
        raise ValueError(f"mode must be one of {PROMPT_MODES}, got {mode!r}")
    return "detailed" if mode == "adaptive" else mode  # type: ignore[return-value]


def round_number(v: float, nd: int = 2) -> float:
    """``v`` rounded to ``nd`` decimals, with no ``-0.0`` (prompts and targets never show a negative zero)."""
    r = round(float(v), nd)
    return 0.0 if r == 0 else r


def points_text(points, nd: int = 2) -> str:
    """JSON text of a point list with every coordinate rounded by :func:`round_number`."""
    return json.dumps([[round_number(c, nd) for c in p] for p in points])


def target_text(sample: Sample, mode: Mode) -> str:
    """The six-tag answer of ``sample``: key objects (boxes in integer pixels), future (metres, 2 decimals).

    NAVSIM samples with ``future_heading`` answer ``[x, y, heading]`` (heading in rad, 3 decimals), nuScenes
    ``[x, y]``. ``detailed`` fills the think sections from the sample's CoT fields; ``fast`` leaves them empty.

    >>> from autodrive_p3.types import Sample
    >>> s = Sample(sample_id="a", source="nuscenes", split="train", scene="s", frames=("f.jpg",) * 6,
    ...            image_size=(448, 252), speed=3.0, history=[(0, -1.5)] * 6, command="straight",
    ...            future=[(0, 1.5 * (t + 1)) for t in range(6)],
    ...            key_objects=[{"label": "car", "bbox_2d": (10, 20, 50, 60), "action": "stop"}])
    >>> print(target_text(s, "fast"))
    <think_perception></think_perception>
    <answer_perception>[{"bbox_2d": [10, 20, 50, 60], "label": "car"}]</answer_perception>
    <think_prediction></think_prediction>
    <answer_prediction>[{"bbox_2d": [10, 20, 50, 60], "action": "stop"}]</answer_prediction>
    <think_planning></think_planning>
    <answer_planning>[[0.0, 1.5], [0.0, 3.0], [0.0, 4.5], [0.0, 6.0], [0.0, 7.5], [0.0, 9.0]]</answer_planning>
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    perception = [{"bbox_2d": [round(c) for c in o.bbox_2d], "label": o.label} for o in sample.key_objects]
    prediction = [{"bbox_2d": [round(c) for c in o.bbox_2d], "action": o.action} for o in sample.key_objects]
    if sample.future_heading:
        planning = json.dumps(
            [
                [round_number(x), round_number(y), round_number(h, 3)]
                for (x, y), h in zip(sample.future, sample.future_heading, strict=True)
            ]
        )
    else:
        planning = points_text(sample.future)
    detailed = mode == "detailed"
    body = {
        "think_perception": sample.think_perception if detailed else "",
        "answer_perception": json.dumps(perception),
        "think_prediction": sample.think_prediction if detailed else "",
        "answer_prediction": json.dumps(prediction),
        "think_planning": sample.think_planning if detailed else "",
        "answer_planning": planning,
    }
    return "\n".join(f"<{t}>{body[t]}</{t}>" for t in TAGS)
