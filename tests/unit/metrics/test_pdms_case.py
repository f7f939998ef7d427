"""The p3-metric-case/1 validator: a valid case passes, each malformed field is named in the error."""

from __future__ import annotations

import json

import pytest

from autodrive_p3.metrics.metric_case import MetricCaseError, read_cases, read_cases_folder, validate_case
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


# The whole message of every other check: the field, what was expected, the value given (the BAD cases above match
# the field only, so a changed message, a lost value or a bound written > for >= went unseen)
STEP_RULE = "step must be an integer in 0..50, strictly increasing; "
NON_EMPTY = "expected a non-empty string, got ''"
RED_STEP = "red_lights[0].steps[0]: expected an integer in 0..50, got "
CHECK_MESSAGES = [
    (("ego", "vx"), "fast", "ego.vx: expected a finite number, got 'fast'"),  # not a number
    (("ego", "vx"), True, "ego.vx: expected a finite number, got True"),  # a bool is no number here
    (("ego", "yaw_rate"), float("inf"), "ego.yaw_rate: expected a finite number, got inf"),  # optional key, checked
    (("ego",), [1.0], "ego: expected an object, got list"),
    (("ego", "vx"), KeyError, "ego: missing key(s) ['vx']"),
    (("ego", "speed"), 1.0, "ego: unknown key(s) ['speed']"),
    (("extra",), 1, "case: unknown key(s) ['extra']"),  # an unknown top-level key
    (("schema",), "p3-metric-case/0", "schema: expected 'p3-metric-case/1', got 'p3-metric-case/0'"),
    (("schema",), KeyError, "schema: expected 'p3-metric-case/1', got None"),
    (("log_name",), "", "log_name: expected a non-empty string, got ''"),  # the optional keys are checked too
    (("timestamp",), "0.5", "timestamp: expected a finite number, got '0.5'"),
    (("scene_type",), "REAL", "scene_type: expected one of ('ORIGINAL', 'SYNTHETIC'), got 'REAL'"),
    (("map", 0), "RB0", "map[0]: expected an object, got str"),
    (("map", 0, "id"), "", "map[0].id: expected a non-empty string, got ''"),
    (
        ("map", 0, "layer"),
        "ROAD",
        "map[0].layer: expected one of ('ROADBLOCK', 'ROADBLOCK_CONNECTOR', 'LANE', 'LANE_CONNECTOR', "
        "'INTERSECTION', 'CARPARK_AREA'), got 'ROAD'",
    ),
    (("map", 1, "polygon"), [[0, 0], [1, 1]], "map[1].polygon: expected at least 3 entries, got 2"),
    (("route_lane_ids",), "L0", "route_lane_ids: expected a list, got str"),
    (("route_lane_ids", 1), 7, "route_lane_ids[1]: expected a non-empty string, got 7"),
    (("centerline",), [[0.0, 0.0, 0.0]], "centerline: expected at least 2 entries, got 1"),
    (("objects",), {}, "objects: expected a list, got dict"),
    (("objects", 0), "a", "objects[0]: expected an object, got str"),
    (("objects",), [obj("a", 20, -1.75)] * 2, "objects[1].track_token: duplicate 'a'"),
    (("objects", 0, "track_token"), "", "objects[0].track_token: expected a non-empty string, got ''"),
    (("objects", 0, "length"), "4.5", "objects[0].length: expected a finite number, got '4.5'"),
    (
        ("objects", 0, "type"),
        "CAR",
        "objects[0].type: expected one of ('VEHICLE', 'PEDESTRIAN', 'BICYCLE', 'TRAFFIC_CONE', 'BARRIER', "
        "'CZONE_SIGN', 'GENERIC_OBJECT'), got 'CAR'",
    ),
    (("objects", 0, "length"), -1.0, "objects[0].length: expected > 0, got -1.0"),
    (("objects", 0, "width"), 0.0, "objects[0].width: expected > 0, got 0.0"),  # 0 itself is out
    (("objects", 0, "height"), 0, "objects[0].height: expected > 0, got 0"),
    (("objects", 0, "states"), [], "objects[0].states: expected at least 1 entries, got 0"),
    (("objects", 0, "states", 1, 0), 0, "objects[0].states[1][0]: " + STEP_RULE + "got 0"),  # repeated step
    (("objects", 0, "states", 1, 0), 1.5, "objects[0].states[1][0]: " + STEP_RULE + "got 1.5"),  # fractional
    (("objects", 0, "states", 0, 0), -1, "objects[0].states[0][0]: " + STEP_RULE + "got -1"),  # before t0
    (("objects", 0, "states", 0, 0), 51, "objects[0].states[0][0]: " + STEP_RULE + "got 51"),  # after 5 s
    (("red_lights",), {}, "red_lights: expected a list, got dict"),
    (("red_lights",), ["C0"], "red_lights[0]: expected an object, got str"),
    (("red_lights",), [{"lane_connector_id": "C0"}], "red_lights[0]: missing key(s) ['steps']"),
    (("red_lights",), [{"lane_connector_id": "", "steps": [1]}], "red_lights[0].lane_connector_id: " + NON_EMPTY),
    (("red_lights",), [{"lane_connector_id": "C0", "steps": 3}], "red_lights[0].steps: expected a list, got int"),
    (("red_lights",), [{"lane_connector_id": "C0", "steps": [1.5]}], RED_STEP + "1.5"),
    (("red_lights",), [{"lane_connector_id": "C0", "steps": [True]}], RED_STEP + "True"),
    (("red_lights",), [{"lane_connector_id": "C0", "steps": [-1]}], RED_STEP + "-1"),
    (("red_lights",), [{"lane_connector_id": "C0", "steps": [51]}], RED_STEP + "51"),
    (("pdm_reference",), [[0, 0, 0]] * 7, "pdm_reference: expected 8 rows, got 7"),
    (("pdm_reference",), [[0, 0, 0]] * 9, "pdm_reference: expected 8 rows, got 9"),
    (("pdm_reference",), [], "pdm_reference: expected 8 rows, got 0"),  # the row count, not a minimum length
    (("human_trajectory",), [[0, 0, 0]] * 7, "human_trajectory: expected 8 rows, got 7"),
    (("human_trajectory", 3), [1.0, float("nan"), 0.0], "human_trajectory[3][1]: expected a finite number, got nan"),
    (("human_trajectory", 3), [1.0, "0", 0.0], "human_trajectory[3][1]: expected a finite number, got '0'"),
    (("past_human",), [], "past_human: expected at least 1 entries, got 0"),
    (("past_human",), [[0.5] + [0] * 7], "past_human: times must be strictly increasing and <= 0, got [0.5]"),
    (
        ("past_human",),
        [[-0.5] + [0] * 7, [-0.5] + [0] * 7],
        "past_human: times must be strictly increasing and <= 0, got [-0.5, -0.5]",  # a repeated time
    ),
]


@pytest.mark.parametrize("path,value,message", CHECK_MESSAGES)
def test_check_messages(path, value, message):
    with pytest.raises(MetricCaseError) as err:
        validate_case(_set(path, value))
    assert str(err.value) == "case tok0: " + message


def test_not_an_object():
    with pytest.raises(MetricCaseError) as err:
        validate_case([1])
    assert str(err.value) == "case ?: expected a JSON object, got list"  # no token to name


# Values on the accepted side of each bound (the object of _set has steps 0..50, the past ends at t = 0)
ACCEPTED = [
    (("red_lights",), [{"lane_connector_id": "C0", "steps": [0, 50]}]),  # red-light steps 0 and 50 are in
    (("timestamp",), 3),  # an int timestamp
    (("log_name",), "log-1"),
    (("scene_type",), "SYNTHETIC"),
    (("ego", "yaw_rate"), 0.1),  # an optional ego key
    (("objects", 0, "states"), [[50, 0.0, 0.0, 0.0, 0.0, 0.0]]),  # a single state at the last step
    (("past_human",), [[-1.0] + [0] * 7, [0.0] + [0] * 7]),  # the last past state at t = 0 exactly
]


@pytest.mark.parametrize("path,value", ACCEPTED)
def test_accepted_values(path, value):
    case = _set(path, value)
    assert validate_case(case) is case


def test_read_cases_errors_and_folder(tmp_path):
    f = tmp_path / "a.jsonl"
    f.write_text(json.dumps(base_case()) + "\n{oops\n")
    with pytest.raises(MetricCaseError, match=r"^.*a\.jsonl:2: Expecting property name"):  # not JSON: file:line
        read_cases(f)
    # a folder: every *.jsonl file, in name order, token -> case; other files ignored
    (tmp_path / "b.jsonl").write_text(json.dumps(base_case(token="t1")) + "\n")
    f.write_text(json.dumps(base_case(token="t0")) + "\n" + json.dumps(base_case(token="t2")) + "\n")
    (tmp_path / "notes.txt").write_text("{oops")
    cases = read_cases_folder(tmp_path)
    assert list(cases) == ["t0", "t2", "t1"] and cases["t1"]["token"] == "t1"
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match=r"empty: no metric-case \*\.jsonl files$"):
        read_cases_folder(empty)
