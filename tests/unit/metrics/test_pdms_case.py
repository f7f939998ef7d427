"""The p3-metric-case/1 validator: a valid case passes, each malformed field is named in the error."""

from __future__ import annotations

import json

import pytest

from autodrive_p3.metrics.metric_case import MetricCaseError, read_cases, validate_case
from tests.unit.metrics.pdms_scenes import base_case, obj


def _set(path, value):
    case = base_case(objects=[obj("a", 20, -1.75)])
    node = case
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return case


BAD = [
    (("schema",), "p3-metric-case/0", "schema"),  # wrong schema version
    (("token",), KeyError, "missing key(s) ['token']"),  # token missing
    (("ego", "vx"), "fast", "ego.vx"),  # non-numeric ego speed
    (("ego", "speed"), 1.0, "unknown key(s) ['speed']"),  # unknown ego key
    (("map", 0, "layer"), "ROAD", "map[0].layer"),  # not a nuPlan layer name
    (("map", 1, "polygon"), [[0, 0], [1, 1]], "map[1].polygon"),  # polygon with 2 points
    (("objects", 0, "type"), "CAR", "objects[0].type"),  # not a navsim object type
    (("objects", 0, "states", 1, 0), 0, "objects[0].states[1][0]"),  # steps not increasing
    (("objects", 0, "states", 0, 0), 51, "objects[0].states[0][0]"),  # step beyond 5 s
    (("objects", 0, "width"), 0.0, "objects[0].width"),  # zero-size box
    (("red_lights",), [{"lane_connector_id": "C0", "steps": [1.5]}], "red_lights[0].steps[0]"),  # fractional step
    (("pdm_reference",), [[0, 0, 0]] * 7, "pdm_reference"),  # 7 poses, not 8
    (("human_trajectory", 3), [1.0, float("nan"), 0.0], "human_trajectory[3][1]"),  # NaN pose
    (("past_human",), [[0.5, 0, 0, 0, 0, 0, 0, 0]], "past_human"),  # past state in the future
    (("scene_type",), "REAL", "scene_type"),  # unknown scene type
]


def test_valid_case_passes():
    case = base_case()
    assert validate_case(case) is case


@pytest.mark.parametrize("path,value,field", BAD)
def test_bad_field_is_named(path, value, field):
    with pytest.raises(MetricCaseError, match=r"case (tok0|\?): ") as err:
        validate_case(_set(path, value))
    assert field in str(err.value)


def test_read_cases_names_file_and_line(tmp_path):
    f = tmp_path / "cases.jsonl"
    f.write_text(json.dumps(base_case()) + "\n" + json.dumps(_set(("ego", "vx"), None)) + "\n")
    with pytest.raises(MetricCaseError, match=r"cases\.jsonl:2: case tok0: ego\.vx"):
        read_cases(f)
    f.write_text(json.dumps(base_case()) + "\n\n")
    assert [c["token"] for c in read_cases(f)] == ["tok0"]


# The whole message of the shared checks (the cases above match the field only)
MESSAGES = [
    (("map",), "x", "case tok0: map: expected a list, got str"),  # not a list
    (("token",), "", "case : token: expected a non-empty string, got ''"),  # empty token
    # a short row, then rows whose numbers numpy cannot hold (2**70: an object array), both naming the field
    (
        ("human_trajectory", 3),
        [1.0, 0.0],
        "case tok0: human_trajectory[3]: expected a list of 3 numbers, got [1.0, 0.0]",
    ),
    (("human_trajectory", 3), [2**70, 0, 0], "case tok0: human_trajectory: expected rows of 3 finite numbers"),
]


@pytest.mark.parametrize("path,value,message", MESSAGES)
def test_error_messages(path, value, message):
    with pytest.raises(MetricCaseError) as err:
        validate_case(_set(path, value))
    assert str(err.value) == message
