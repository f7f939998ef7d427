"""CoT prompts, verification rules, the template teacher and the synthesis loop (no network)."""

from __future__ import annotations

import dataclasses
import re

import pytest

from autodrive_p3.data.cot import CotChecks, StageOutput, TemplateTeacher, fast_view, synthesize
from autodrive_p3.data.cot.prompts import perception_prompt, prediction_planning_prompt
from autodrive_p3.data.cot.verify import assemble, check_chain, check_perception, mentioned_classes

from .fakes import echo_answer, make_sample

S = make_sample(0)


def test_prompts_are_the_papers():
    # verbatim appendix text with our image size and horizon; stage 2 is fed the perception result
    p1 = perception_prompt(S)
    assert p1.startswith("I will provide you with a final frame image of video, an original question")
    assert "The image size is 448x252." in p1 and '"label": "pedestrian"' in p1
    perceived = check_perception(echo_answer(p1), S, 0.5)[1]
    p2 = prediction_planning_prompt(S, perceived.objects, perceived.think)
    assert "Video Context: Let me think, oh I see the key objects." in p2
    assert "Planning trajectory is 6 points in the next 3 seconds" in p2
    assert "Prediction Answer: \n[" in p2 and '"action": "stop"' in p2
    navsim = make_sample(0, "navsim")
    assert "8 points in the next 4 seconds" in prediction_planning_prompt(navsim, (), "x")


def _stage1(answer: str, think: str = "I see two objects.") -> str:
    return f"<think>{think}</think>\n<answer>{answer}</answer>"


GOOD1 = echo_answer(perception_prompt(S))

PERCEPTION_CASES = [
    # the labelled answer with reasoning
    (GOOD1, None),
    # not the two tags
    ("I see two objects.", "perception:format"),
    # empty reasoning
    (_stage1('[{"bbox_2d": [1, 2, 3, 4], "label": "car"}]', think=" "), "perception:empty_think"),
    # broken JSON
    (_stage1("[{"), "perception:bad_json"),
    # one object missing
    (_stage1('[{"bbox_2d": [50, 100, 100, 150], "label": "car"}]'), "perception:boxes"),
    # right boxes, wrong label
    (
        _stage1(
            '[{"bbox_2d": [50, 100, 100, 150], "label": "car"}, {"bbox_2d": [110, 100, 160, 150], "label": "bus"}]'
        ),
        "perception:labels",
    ),
    # boxes shifted below the IoU threshold
    (
        _stage1(
            '[{"bbox_2d": [80, 100, 130, 150], "label": "car"}, {"bbox_2d": [140, 100, 190, 150], "label": "pedestrian"}]'  # noqa: E501
        ),
        "perception:boxes",
    ),
]


@pytest.mark.parametrize(("text", "reason"), PERCEPTION_CASES)
def test_check_perception(text, reason):
    assert check_perception(text, S, 0.5)[0] == reason


PERCEIVED = check_perception(GOOD1, S, 0.5)[1]
GOOD2 = echo_answer(prediction_planning_prompt(S, PERCEIVED.objects, PERCEIVED.think))


def _chain(stage2: str) -> str:
    return assemble(PERCEIVED.think, PERCEIVED.answer, stage2)


CHAIN_CASES = [
    # the labelled answers with reasoning
    (GOOD2, None),
    # stage 2 missing a tag
    (GOOD2.replace("</answer_planning>", ""), "format:missing_tag"),
    # empty planning reasoning
    (GOOD2.replace("Speed times 0.5 s per step.", ""), "format:empty_think"),
    # a contradicted action
    (GOOD2.replace('"action": "stop"', '"action": "left"'), "prediction:actions"),
    # the trajectory off by more than the tolerance
    (GOOD2.replace("[0.6, 12.0]", "[1.6, 12.0]"), "planning:trajectory"),
    # reasoning about a class perception never produced
    (GOOD2.replace("Each object keeps its motion.", "The bus will stop."), "grounding:class"),
    # reasoning about a box perception never produced
    (GOOD2.replace("Each object keeps its motion.", "The car at [300, 10, 340, 40] stops."), "grounding:box"),
    # reasoning about a perceived box and class is fine
    (GOOD2.replace("Each object keeps its motion.", "The cars at [50, 100, 100, 150] stop."), None),
]


@pytest.mark.parametrize(("stage2", "reason"), CHAIN_CASES)
def test_check_chain(stage2, reason):
    assert check_chain(_chain(stage2), S, PERCEIVED.objects, 0.5, 0.1)[0] == reason


def test_mentioned_classes_plurals():
    # plural forms and case; "buses" -> bus
    assert mentioned_classes("Two Buses, three motorcycles and a truck") == ["bus", "motorcycle", "truck"]


@pytest.mark.parametrize("source", ["nuscenes", "navsim"])
@pytest.mark.parametrize("n_objects", [0, 1, 3])
def test_template_teacher_passes_its_own_checks(source, n_objects):
    # the offline teacher's chains parse as six tags, agree with the labels and are grounded
    samples = [dataclasses.replace(make_sample(i, source, n_objects=n_objects), speed=0.5 * i) for i in range(5)]
    samples[0] = dataclasses.replace(samples[0], history=[(-0.001, -2.0 * k) for k in range(4, 0, -1)])
    result = synthesize(samples, TemplateTeacher(), CotChecks())
    assert result.report["pass_rate"] == 1.0, result.dropped
    for s in result.kept:
        assert s.think_perception and s.think_prediction and s.think_planning
        assert "0.5 s" in s.think_planning  # numbers worked out per 0.5 s
        assert not re.search(r"-0(?![.\d])", s.think_planning)  # no negative zeros in the arithmetic
    assert {s.sample_id for s in fast_view(result.kept)} == {s.sample_id for s in samples}
    assert all(not (f.think_perception or f.think_planning) for f in fast_view(result.kept))


def test_template_is_deterministic_and_varies_with_attempt():
    t = TemplateTeacher()
    samples = [make_sample(i) for i in range(6)]
    a0 = [o.text for o in t.perception(samples, 0)]
    assert a0 == [o.text for o in t.perception(samples, 0)]
    assert a0 != [o.text for o in t.perception(samples, 1)]


class Scripted:
    """A teacher that answers stage 1 / stage 2 from scripts of texts per attempt (None = request error)."""

    name = "scripted"

    def __init__(self, stage1: list, stage2: list):
        self.stage1, self.stage2 = stage1, stage2
        self.calls = []

    def perception(self, samples, attempt):
        self.calls.append(("perception", attempt, len(samples)))
        return [_out(self.stage1[attempt], perception_prompt(s)) for s in samples]

    def prediction_planning(self, samples, perceived, attempt):
        self.calls.append(("stage2", attempt, len(samples)))
        return [
            _out(self.stage2[attempt], prediction_planning_prompt(s, p.objects, p.think))
            for s, p in zip(samples, perceived, strict=True)
        ]


def _out(kind, prompt):
    if kind is None:
        return StageOutput(None, "http_500")
    return StageOutput(echo_answer(prompt) if kind == "good" else kind)


SYNTH_CASES = [
    # first try good
    (["good"], ["good"], 1, {}, {}),
    # perception malformed once, regenerated
    (["junk", "good"], ["good"], 1, {}, {"perception:format": 1}),
    # stage 2 request fails once, regenerated
    (["good"], [None, "good"], 1, {}, {"teacher:http_500": 1}),
    # always malformed: dropped after 2 attempts
    (["junk", "junk"], [], 0, {"perception:format": 1}, {"perception:format": 2}),
]


@pytest.mark.parametrize(("s1", "s2", "kept", "dropped", "failed"), SYNTH_CASES)
def test_synthesize_regenerates_then_drops(s1, s2, kept, dropped, failed):
    teacher = Scripted(s1, s2)
    result = synthesize([S], teacher, CotChecks(max_attempts=2))
    assert len(result.kept) == kept
    assert result.report["dropped_by_reason"] == dropped
    assert result.report["failed_attempts_by_reason"] == failed
    if kept:
        k = result.kept[0]
        assert k.think_perception.startswith("Let me think") and k.think_planning == "Speed times 0.5 s per step."
    assert result.report["first_try_pass_rate"]["perception"] == (1.0 if s1[0] == "good" else 0.0)
