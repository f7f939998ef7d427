"""The P3 answer format: the parser (well-formed answers, every failure reason, tolerance, conversational
completions) and the renderer of a labelled sample."""

from __future__ import annotations

import json
import random

import pytest

from autodrive_p3.answer import (
    MAX_CHARS,
    TAGS,
    P3Answer,
    ParseFailure,
    PerceivedObject,
    PredictedObject,
    completion_text,
    parse,
    points_text,
    render,
    target_text,
)
from tests.factories import make_sample

PERC = '[{"bbox_2d": [10, 20, 60, 80], "label": "car"}]'
PRED = '[{"bbox_2d": [10, 20, 60, 80], "action": "stop"}]'
PLAN = "[[0.0, 1.0], [0.1, 2.0], [0.2, 3.0], [0.3, 4.0], [0.4, 5.0], [0.5, 6.0]]"


def six(tp="", ap=PERC, tq="", aq=PRED, tl="", al=PLAN, sep="\n") -> str:
    values = (tp, ap, tq, aq, tl, al)
    return sep.join(f"<{t}>{v}</{t}>" for t, v in zip(TAGS, values, strict=True))


OK_CASES = [
    # fast mode: empty think sections
    (six(), True, 6),
    # detailed mode: free text in the think sections, including JSON-looking text and angle brackets
    (six(tp="I see a car <at> [1,2].", tq="It will stop.", tl="Slow down: 3 < 4."), False, 6),
    # whitespace and newlines around tags and inside answer sections
    ("\n  " + six(ap=f"\n  {PERC}  \n", al=f" {PLAN}\n", sep="\n\n ") + "  \n", True, 6),
    # ```json fences inside answer sections
    (six(ap=f"```json\n{PERC}\n```", al=f"```\n{PLAN}```"), True, 6),
    # no separator between sections
    (six(sep=""), True, 6),
    # empty object lists are valid answers
    (six(ap="[]", aq="[]"), True, 6),
    # NAVSIM: 8 waypoints with headings
    (six(al=str([[0.0, i, 0.01 * i] for i in range(1, 9)])), True, 8),
    # integers are numbers
    (six(al="[[0, 1], [0, 2]]"), True, None),
]


@pytest.mark.parametrize(("text", "fast", "n"), OK_CASES)
def test_well_formed(text, fast, n):
    a = parse(text, n_waypoints=n)
    assert isinstance(a, P3Answer), a
    assert a.ok and a.is_fast is fast
    assert all(len(p) == len(a.planning[0]) for p in a.planning)


FAIL_CASES = [
    # plain prose
    ("Go straight at 5 m/s.", "missing_tag", "think_perception"),
    # a closing tag missing
    (six().replace("</answer_planning>", ""), "missing_tag", "answer_planning"),
    # a section repeated
    (six() + "<think_planning>x</think_planning>", "duplicate_tag", "think_planning"),
    # prediction before perception
    (
        six().replace("perception", "TMP").replace("prediction", "perception").replace("TMP", "prediction"),
        "tag_order",
        "think_prediction",
    ),
    # a preamble before the first tag
    ("Sure! " + six(), "extra_text", None),
    # a trailing remark after the last tag
    (six() + " Done.", "extra_text", None),
    # text between two sections
    (six(sep="\nthen\n"), "extra_text", None),
    # broken JSON in planning
    (six(al="[[0, 1], [0, 2]"), "bad_json", "answer_planning"),
    # empty answer section
    (six(ap=""), "bad_json", "answer_perception"),
    # perception item without a label
    (six(ap='[{"bbox_2d": [1, 2, 3, 4]}]'), "bad_schema", "answer_perception"),
    # a box with 3 numbers
    (six(aq='[{"bbox_2d": [1, 2, 3], "action": "stop"}]'), "bad_schema", "answer_prediction"),
    # a string coordinate
    (six(al='[["0", 1]]'), "bad_schema", "answer_planning"),
    # non-finite coordinate (Python's json accepts NaN)
    (six(al="[[NaN, 1]]"), "bad_schema", "answer_planning"),
    # a dict instead of a list of waypoints
    (six(al='{"x": 1}'), "bad_schema", "answer_planning"),
    # mixed waypoint widths
    (six(al="[[0, 1], [0, 2, 0.1]]"), "bad_schema", "answer_planning"),
    # booleans are not numbers
    (six(al="[[true, 1]]"), "bad_schema", "answer_planning"),
    # wrong number of waypoints for the benchmark
    (six(al="[[0, 1], [0, 2]]"), "waypoint_count", "answer_planning"),
]


@pytest.mark.parametrize(("text", "reason", "tag"), FAIL_CASES)
def test_failures(text, reason, tag):
    f = parse(text, n_waypoints=6)
    assert isinstance(f, ParseFailure)
    assert not f
    assert (f.reason, f.tag) == (reason, tag), f
    assert f.detail


# Every failure names what went wrong in its detail (the CoT verification and the eval reports show it): the exact
# text per reason, including the truncations that keep a detail short.
DETAIL_CASES = [
    # a closing tag missing: the detail shows the closing form
    (six().replace("</answer_planning>", ""), "missing_tag", "answer_planning", "</answer_planning> not found"),
    # an opening tag missing (not only a closing one)
    (six().replace("<think_perception>", ""), "missing_tag", "think_perception", "<think_perception> not found"),
    # an opening tag repeated
    (six() + "<answer_planning>", "duplicate_tag", "answer_planning", "<answer_planning> occurs 2 times"),
    # first out-of-order tag an opening one where an opening one was due
    (
        six().replace("perception", "TMP").replace("prediction", "perception").replace("TMP", "prediction"),
        "tag_order",
        "think_prediction",
        "expected <think_perception>, found <think_prediction>",
    ),
    # an opening tag where a closing one was due (nested sections)
    (
        six().replace("</think_perception>\n<answer_perception>", "<answer_perception></think_perception>"),
        "tag_order",
        "answer_perception",
        "expected </think_perception>, found <answer_perception>",
    ),
    # a closing tag where an opening one was due
    (
        six()
        .replace("<answer_perception>", "QQ")
        .replace("</answer_perception>", "<answer_perception>")
        .replace("QQ", "</answer_perception>"),
        "tag_order",
        "answer_perception",
        "expected <answer_perception>, found </answer_perception>",
    ),
    # text between the last two sections (the gaps are checked up to the last one)
    (
        six().replace("</think_planning>\n", "</think_planning> and then "),
        "extra_text",
        None,
        "text outside the tags: 'and then'",
    ),
    # the snippet of extra text is cut at 40 characters
    ("x" * 50 + six(), "extra_text", None, f"text outside the tags: {'x' * 40!r}"),
    # a whitespace-only answer section
    (six(ap="  "), "bad_json", "answer_perception", "empty answer section"),
    # JSON nested beyond Python's recursion limit
    (six(al="[" * 5000 + "]" * 5000), "bad_json", "answer_planning", "nested too deeply"),
    # Python's int-parsing limit: its message cut at 120 characters
    (
        six(al="[[" + "1" * 5000 + ", 1]]"),
        "bad_json",
        "answer_planning",
        "Exceeds the limit (4300 digits) for integer string conversion: value has 5000 digits; use "
        "sys.set_int_max_str_digits() t",
    ),
    # every coordinate a string (not only the first)
    (six(al='[["0", "1"]]'), "bad_schema", "answer_planning", "[0]: expected a number, got '0'"),
    (six(al="[[" + "9" * 400 + ", 1]]"), "bad_schema", "answer_planning", "[0]: number out of range (400 digits)"),
    (six(al="[[NaN, 1]]"), "bad_schema", "answer_planning", "[0]: non-finite number nan"),
    # a 100-number box: the detail cut at 160 characters
    (
        six(ap=json.dumps([{"bbox_2d": list(range(100)), "label": "car"}])),
        "bad_schema",
        "answer_perception",
        "[0].bbox_2d: expected [x1, y1, x2, y2], got [" + ", ".join(map(str, range(31))) + ", 3",
    ),
    (
        six(ap='[{"bbox_2d": [0, 0, "1", 1], "label": "car"}]'),
        "bad_schema",
        "answer_perception",
        "[0].bbox_2d: expected a number, got '1'",
    ),
    (
        six(ap='[{"bbox_2d": [0, 0, 1000001, 1], "label": "car"}]'),
        "absurd_value",
        "answer_perception",
        "[0].bbox_2d: |coordinate| above 1e+06 px",
    ),
    (
        six(ap='{"bbox_2d": [1, 2, 3, 4]}'),
        "bad_schema",
        "answer_perception",
        "expected a JSON list of objects, got dict",
    ),
    (six(ap="[3]"), "bad_schema", "answer_perception", "[0]: expected an object, got 3"),
    (
        six(ap='[{"bbox_2d": [1, 2, 3, 4]}]'),
        "bad_schema",
        "answer_perception",
        "[0]: expected keys 'bbox_2d' and 'label', got ['bbox_2d']",
    ),
    (
        six(aq='[{"bbox_2d": [1, 2, 3, 4], "action": 3}]'),
        "bad_schema",
        "answer_prediction",
        "[0].action: expected a string, got 3",
    ),
    # an empty plan is no plan, even without a required waypoint count
    (six(al="[]"), "bad_schema", "answer_planning", "expected a non-empty list of [x, y] waypoints, got []"),
    # a long non-list: the detail cut at 120 characters
    (
        six(al=json.dumps({"x": "a" * 200})),
        "bad_schema",
        "answer_planning",
        "expected a non-empty list of [x, y] waypoints, got {'x': '" + "a" * 62,
    ),
    # four numbers per waypoint
    (
        six(al="[[0, 1, 2, 3]]"),
        "bad_schema",
        "answer_planning",
        "[0]: expected [x, y] or [x, y, heading], got [0, 1, 2, 3]",
    ),
    # the absurd-waypoint detail shows x, y (not the heading)
    (
        six(al="[[20000, 1, 0.5]]"),
        "absurd_value",
        "answer_planning",
        "[0]: |coordinate| above 10000 m: [20000.0, 1.0]",
    ),
    (six(al="[[0, 1], [0, 2, 0.1]]"), "bad_schema", "answer_planning", "waypoints mix [x, y] and [x, y, heading]"),
]


@pytest.mark.parametrize(("text", "reason", "tag", "detail"), DETAIL_CASES)
def test_failure_details(text, reason, tag, detail):
    f = parse(text)
    assert (f.reason, f.tag, f.detail) == (reason, tag, detail)


# The absurd-value bounds are strict: |coordinate| = 1e6 px (boxes) and 1e4 m (waypoints, x and y) still parse.
BOUND_CASES = [
    (six(ap='[{"bbox_2d": [-1000000, 0, 1000000, 1], "label": "car"}]'), True),
    (six(ap='[{"bbox_2d": [0, 0, 1000000.5, 1], "label": "car"}]'), False),
    (six(al="[[10000, 1]]"), True),
    (six(al="[[-10000.01, 1]]"), False),
    (six(al="[[0, -10000]]"), True),
    (six(al="[[0, 10000.01]]"), False),
]


@pytest.mark.parametrize(("text", "ok"), BOUND_CASES)
def test_absurd_value_bounds(text, ok):
    result = parse(text)
    assert result.ok is ok and (ok or result.reason == "absurd_value")


def test_failure_keeps_the_sections_that_parsed():
    f = parse(six(al="[[0, 1]"))
    assert f.reason == "bad_json"
    assert set(f.sections) == {"answer_perception", "answer_prediction"}
    assert f.sections["answer_perception"][0].label == "car"


def test_not_text():
    # None, numbers and message lists without text are failures, never exceptions
    for bad in (None, 3, [], [{"role": "assistant"}]):
        assert parse(bad).reason == "not_text"


def test_conversational_forms_equal_plain():
    text = six()
    plain = parse(text)
    assert parse([{"role": "assistant", "content": text}]) == plain
    assert parse([{"role": "assistant", "content": [{"type": "text", "text": text}]}]) == plain
    assert completion_text([{"role": "user", "content": "q"}, {"role": "assistant", "content": "a"}]) == "a"


def test_completion_text_picks_the_last_assistant_message():
    # a single message dict is a conversation of one
    assert parse({"role": "assistant", "content": six()}) == parse(six())
    # the last *assistant* message, even when a user message follows it
    assert completion_text([{"role": "assistant", "content": "a"}, {"role": "user", "content": "q"}]) == "a"
    # a message without a role is the assistant's
    assert completion_text([{"content": "a"}, {"role": "user", "content": "q"}]) == "a"
    # no assistant message at all: the last message
    assert completion_text([{"role": "user", "content": "q"}, {"role": "system", "content": "s"}]) == "s"


def test_completion_text_parts():
    # the text parts of a message's content, joined with nothing between them
    content = [{"type": "text", "text": "<think_perception>"}, {"type": "text", "text": "x"}]
    assert completion_text([{"role": "assistant", "content": content}]) == "<think_perception>x"
    # a part without a type is text; parts of another type (even with a text field) and non-dicts are skipped
    content = [{"text": "a"}, {"type": "image", "text": "caption"}, "b", {"type": "text", "text": "c"}]
    assert completion_text([{"role": "assistant", "content": content}]) == "ac"


def test_not_text_and_too_long_details():
    # the detail names the type that is not text, and the length against the limit
    assert parse(3).detail == "expected a string or chat messages, got int"
    assert parse("x" * (MAX_CHARS + 1)).detail == f"{MAX_CHARS + 1} characters, the limit is {MAX_CHARS}"


def test_max_chars_is_inclusive():
    # a completion of exactly MAX_CHARS characters is parsed; one more is too long
    text = six()
    assert parse(text + " " * (MAX_CHARS - len(text))).ok
    assert parse(text + " " * (MAX_CHARS + 1 - len(text))).reason == "too_long"


def test_values():
    a = parse(six(al="[[-1.5, 2], [0, 4.25]]"))
    assert a.planning == ((-1.5, 2.0), (0.0, 4.25))
    assert a.perception[0].bbox_2d == (10.0, 20.0, 60.0, 80.0)
    assert a.prediction[0].action == "stop"


def test_invalid_box_parses():
    # geometry is the rewards' business: an x2 <= x1 box is well-formed text
    assert parse(six(ap='[{"bbox_2d": [60, 20, 10, 80], "label": "car"}]')).ok


@pytest.mark.parametrize("seed", range(20))
def test_render_round_trip(seed):
    # invariant: parse(render(a)) == a for random answers
    rng = random.Random(seed)

    def box():
        x, y = rng.uniform(0, 400), rng.uniform(0, 200)
        return (x, y, x + rng.uniform(1, 50), y + rng.uniform(1, 50))

    n = rng.randint(0, 4)
    a = P3Answer(
        think_perception=rng.choice(["", "cars ahead"]),
        perception=tuple(PerceivedObject(box(), "car") for _ in range(n)),
        think_prediction=rng.choice(["", "it stops"]),
        prediction=tuple(PredictedObject(box(), rng.choice(["stop", "straight"])) for _ in range(rng.randint(0, 3))),
        think_planning=rng.choice(["", "slow"]),
        planning=tuple((rng.uniform(-3, 3), rng.uniform(0, 30)) for _ in range(6)),
    )
    assert parse(render(a), n_waypoints=6) == a


@pytest.mark.parametrize("seed", range(10))
def test_random_garbage_never_raises(seed):
    # invariant: arbitrary mutations of a valid answer give an answer or a failure, never an exception
    rng = random.Random(seed)
    chars = list(six(tp="a", tl="b"))
    for _ in range(30):
        i = rng.randrange(len(chars))
        chars[i] = rng.choice('<>/[]{}",: x0')
        result = parse("".join(chars), n_waypoints=6)
        assert isinstance(result, P3Answer | ParseFailure)


# --- target_text: the renderer of a labelled sample ---


def test_fast_target_has_empty_thinks_detailed_keeps_them(tmp_path):
    s = make_sample(tmp_path, "nuscenes", index=0)  # index 0 carries think text
    assert "<think_perception></think_perception>" in target_text(s, "fast")
    assert f"<think_perception>{s.think_perception}</think_perception>" in target_text(s, "detailed")


def test_target_parses_back_to_the_labels(tmp_path):
    for source, n in (("nuscenes", 6), ("navsim", 8)):
        s = make_sample(tmp_path, source, index=0)
        a = parse(target_text(s, "detailed"), n_waypoints=n)
        assert a.ok, a
        assert [p[:2] for p in a.planning] == [tuple(round(c, 2) for c in p) for p in s.future]
        assert [o.label for o in a.perception] == [o.label for o in s.key_objects]


def test_target_rejects_an_unknown_mode(tmp_path):
    with pytest.raises(ValueError, match="mode must be one of"):
        target_text(make_sample(tmp_path, "nuscenes"), "slow")


def _six_with(planning: str = "[[0, 1]]", perception: str = "[]") -> str:
    from autodrive_p3.answer import TAGS

    bodies = ["", perception, "", "[]", "", planning]
    return "".join(f"<{t}>{b}</{t}>" for t, b in zip(TAGS, bodies, strict=True))


@pytest.mark.parametrize(
    ("completion", "reason"),
    [
        (_six_with("[[" + "1" * 5000 + ", 1]]"), "bad_json"),  # ValueError: Exceeds the limit (4300 digits)
        (_six_with("[[" + "9" * 400 + ", 1]]"), "bad_schema"),  # OverflowError: int too large to convert to float
        (_six_with(perception='[{"bbox_2d": [' + "9" * 400 + ', 0, 1, 1], "label": "car"}]'), "bad_schema"),
        (_six_with("[[1e20, 1]]"), "absurd_value"),  # finite but no plan: |coordinate| > 1e4 m
        (_six_with(perception='[{"bbox_2d": [0, 0, 1e300, 1], "label": "car"}]'), "absurd_value"),
        ([{"role": "assistant", "content": [{"type": "text", "text": None}]}], "not_text"),  # TypeError before
        ([{"role": "assistant", "content": [{"type": "text", "text": ["a", "b"]}]}], "not_text"),
        (_six_with("[[0, 1]]" + " " * 3_000_000), "too_long"),  # took 2-3 s to parse
    ],
)
def test_hostile_model_text_fails_with_a_reason(completion, reason):
    import time

    t0 = time.perf_counter()
    result = parse(completion)
    assert not result.ok and result.reason == reason
    assert time.perf_counter() - t0 < 0.1


def _navsim_sample(tmp_path, **changes):
    import dataclasses

    s = make_sample(tmp_path, "navsim", index=0)
    future = [(0.004 * (t + 1) - 0.02, 1.23456 * (t + 1)) for t in range(8)]  # x -0.016 .. 0.012 (-0.004 -> -0.0)
    base = dict(
        future=future,
        future_heading=tuple(0.01234 * t - 0.0004 for t in range(8)),  # heading -0.0004 -> -0.0 at 3 decimals
        key_objects=[{"label": "car", "bbox_2d": (10.4, 20.6, 50.5, 61.5), "action": "stop"}],
        think_perception="one car",
        think_prediction="it stops",
        think_planning="slow down",
    )
    return dataclasses.replace(s, **(base | changes))


def test_target_text_exact_detailed_navsim(tmp_path):
    # metres to 2 decimals, heading to 3, boxes to integer pixels (half to even), no -0.0, every think section
    got = target_text(_navsim_sample(tmp_path), "detailed")
    assert got.splitlines() == [
        "<think_perception>one car</think_perception>",
        '<answer_perception>[{"bbox_2d": [10, 21, 50, 62], "label": "car"}]</answer_perception>',
        "<think_prediction>it stops</think_prediction>",
        '<answer_prediction>[{"bbox_2d": [10, 21, 50, 62], "action": "stop"}]</answer_prediction>',
        "<think_planning>slow down</think_planning>",
        "<answer_planning>[[-0.02, 1.23, 0.0], [-0.01, 2.47, 0.012], [-0.01, 3.7, 0.024], [0.0, 4.94, 0.037], "
        "[0.0, 6.17, 0.049], [0.0, 7.41, 0.061], [0.01, 8.64, 0.074], [0.01, 9.88, 0.086]]</answer_planning>",
    ]


def test_target_text_fast_empties_every_think_section(tmp_path):
    got = target_text(_navsim_sample(tmp_path), "fast")
    for tag in ("think_perception", "think_prediction", "think_planning"):
        assert f"<{tag}></{tag}>" in got


def test_points_text_decimals():
    # nd reaches every coordinate; no -0.0 at any precision
    assert points_text([(1.23456, -0.0004)], nd=3) == "[[1.235, 0.0]]"
    assert points_text([(1.23456, -0.004)]) == "[[1.23, 0.0]]"


def test_target_text_nuscenes_points(tmp_path):
    # nuScenes: [x, y] only, 2 decimals, no -0.0
    import dataclasses

    s = dataclasses.replace(make_sample(tmp_path, "nuscenes", index=0), future=[(-0.001, 0.557), (1.0061, 2.0)] * 3)
    assert target_text(s, "fast").splitlines()[-1] == (
        "<answer_planning>[[0.0, 0.56], [1.01, 2.0], [0.0, 0.56], [1.01, 2.0], [0.0, 0.56], [1.01, 2.0]]"
        "</answer_planning>"
    )
