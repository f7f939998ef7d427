"""The ``p3-metric-case/1`` schema: one NAVSIM-style scoring scene as plain JSON, and its validator.

A metric case holds everything the PDM scorer (``metrics.pdms``) needs, the same information as a navsim
``MetricCache`` but without nuPlan objects. The synthetic world writes one case per scene token
(``data/world/navsim/metric_cases/<split>.jsonl``, one JSON object per line); ``navsim_adapter`` converts a real
navsim metric cache into it.

Frames and units: global frame, metres, radians, seconds; the ego is referenced at its REAR AXLE (nuPlan
convention). Relative trajectories (``pdm_reference``, ``human_trajectory``, the candidate poses) are 8 poses
``[x, y, heading]`` at 0.5 s, 1 = t0 + 0.5 s, x forward, y left, relative to the rear axle at t0.

Required keys::

    schema            "p3-metric-case/1"
    token             str, the scene token (NAVSIM samples' metric_ref)
    ego               {x, y, heading, vx, vy, ax, ay, tire_angle}; vx..ay in the ego frame (rear axle)
                      optional: yaw_rate, yaw_acc, steering_rate (default 0; nuPlan's angular velocity,
                      angular acceleration and tire steering rate of the initial state)
    map               [{id: str, layer: one of MAP_LAYERS, polygon: [[x, y], ...] (>= 3 points)}]
                      the drivable-area map around the ego. As in the reference drivable map, LANE and
                      LANE_CONNECTOR polygons are the lanes, ROADBLOCK / INTERSECTION / CARPARK_AREA polygons make
                      the drivable area; ROADBLOCK_CONNECTOR polygons are accepted but, like in navsim (which
                      keeps only their lane connectors), are not drivable area by themselves: nuPlan covers them
                      with INTERSECTION polygons.
    route_lane_ids    [str]: on-route LANE / LANE_CONNECTOR ids (oncoming traffic = centre off these lanes)
    centerline        [[x, y, heading], ...] (>= 2 points): the route centreline (progress, lane keeping)
    objects           [{track_token: str, type: one of OBJECT_TYPES, length, width, height,
                        states: [[step, x, y, heading, vx, vy], ...]}]
                      box centre, global velocity; step on the 0.1 s grid from t0 (int 0..50, strictly
                      increasing); an object exists only at its listed steps. v1 reads steps 0..50, v2 0..40.
    red_lights        [{lane_connector_id: str, steps: [int, ...]}]: steps (0..40) at which that lane connector's
                      light is red (v2 traffic-light compliance; ignored by v1). As in navsim, only connectors that
                      are on the route and have a LANE_CONNECTOR polygon in ``map`` count.
    pdm_reference     8 x [x, y, heading]: the PDM-Closed proposal (relative, 0.5 s)
    human_trajectory  8 x [x, y, heading]: the logged human future (relative, 0.5 s; human penalty filter)
    past_human        [[t, x, y, heading, vx, vy, ax, ay], ...]: logged past ego states (global, t <= 0, 0.5 s
                      apart, increasing t, typically t = -1.5, -1.0, -0.5, 0), for v2 history comfort

Optional keys: ``log_name`` (str) and ``timestamp`` (s) pair consecutive frames of one log for v2 extended
comfort; ``scene_type`` ("ORIGINAL" default, or "SYNTHETIC": the human penalty filter applies to ORIGINAL only).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

SCHEMA = "p3-metric-case/1"
MAP_LAYERS = ("ROADBLOCK", "ROADBLOCK_CONNECTOR", "LANE", "LANE_CONNECTOR", "INTERSECTION", "CARPARK_AREA")
OBJECT_TYPES = ("VEHICLE", "PEDESTRIAN", "BICYCLE", "TRAFFIC_CONE", "BARRIER", "CZONE_SIGN", "GENERIC_OBJECT")
EGO_KEYS = ("x", "y", "heading", "vx", "vy", "ax", "ay", "tire_angle")
EGO_OPTIONAL = ("yaw_rate", "yaw_acc", "steering_rate")
MAX_STEP = 50
SCENE_TYPES = ("ORIGINAL", "SYNTHETIC")


class MetricCaseError(ValueError):
    """A metric case does not follow ``p3-metric-case/1``; the message names the case and the field."""


def _num(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise MetricCaseError(f"{field}: expected a finite number, got {value!r}")
    return float(value)


def _list(value: Any, field: str, min_len: int = 0) -> list:
    if not isinstance(value, list):
        raise MetricCaseError(f"{field}: expected a list, got {type(value).__name__}")
    if len(value) < min_len:
        raise MetricCaseError(f"{field}: expected at least {min_len} entries, got {len(value)}")
    return value


def _str(value: Any, field: str) -> str:
    if not isinstance(value, str) or not value:
        raise MetricCaseError(f"{field}: expected a non-empty string, got {value!r}")
    return value


def _rows(value: Any, field: str, width: int, min_len: int = 0, exact_len: int | None = None) -> None:
    rows = _list(value, field, min_len)
    if exact_len is not None and len(rows) != exact_len:
        raise MetricCaseError(f"{field}: expected {exact_len} rows, got {len(rows)}")
    try:  # fast path: a rectangular array of finite ints/floats (no bools, no strings)
        arr = np.asarray(rows)
        if arr.shape == (len(rows), width) and arr.dtype.kind in "iuf" and np.isfinite(arr).all():
            return
    except (ValueError, TypeError):
        pass
    for i, row in enumerate(rows):  # slow path, to name the offending element
        if not isinstance(row, list) or len(row) != width:
            raise MetricCaseError(f"{field}[{i}]: expected a list of {width} numbers, got {row!r}")
        for j, v in enumerate(row):
            _num(v, f"{field}[{i}][{j}]")
    raise MetricCaseError(f"{field}: expected rows of {width} finite numbers")


def _check_keys(obj: Any, field: str, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> dict:
    if not isinstance(obj, dict):
        raise MetricCaseError(f"{field}: expected an object, got {type(obj).__name__}")
    missing = [k for k in required if k not in obj]
    if missing:
        raise MetricCaseError(f"{field}: missing key(s) {missing}")
    unknown = sorted(set(obj) - set(required) - set(optional))
    if unknown:
        raise MetricCaseError(f"{field}: unknown key(s) {unknown}")
    return obj


def validate_case(case: Any) -> dict:
    """Check ``case`` against ``p3-metric-case/1``; return it unchanged or raise ``MetricCaseError``.

    The error names the case token (when readable) and the offending field, e.g. ``objects[2].states[0][0]``.

    >>> try:
    ...     validate_case({"token": "t1", "schema": "p3-metric-case/0"})
    ... except MetricCaseError as e:
    ...     print(e)
    case t1: schema: expected 'p3-metric-case/1', got 'p3-metric-case/0'
    """
    token = case.get("token", "?") if isinstance(case, dict) else "?"
    try:
        _validate(case)
    except MetricCaseError as e:
        raise MetricCaseError(f"case {token}: {e}") from None
    return case


def _validate(case: Any) -> None:
    if not isinstance(case, dict):
        raise MetricCaseError(f"expected a JSON object, got {type(case).__name__}")
    if case.get("schema") != SCHEMA:
        raise MetricCaseError(f"schema: expected {SCHEMA!r}, got {case.get('schema')!r}")
    required = ("schema", "token", "ego", "map", "route_lane_ids", "centerline", "objects", "red_lights")
    required += ("pdm_reference", "human_trajectory", "past_human")
    _check_keys(case, "case", required, ("log_name", "timestamp", "scene_type"))
    _str(case["token"], "token")
    if "log_name" in case:
        _str(case["log_name"], "log_name")
    if "timestamp" in case:
        _num(case["timestamp"], "timestamp")
    if case.get("scene_type", "ORIGINAL") not in SCENE_TYPES:
        raise MetricCaseError(f"scene_type: expected one of {SCENE_TYPES}, got {case['scene_type']!r}")

    ego = _check_keys(case["ego"], "ego", EGO_KEYS, EGO_OPTIONAL)
    for k in ego:
        _num(ego[k], f"ego.{k}")

    ids = set()
    for i, m in enumerate(_list(case["map"], "map")):
        f = f"map[{i}]"
        _check_keys(m, f, ("id", "layer", "polygon"))
        ids.add(_str(m["id"], f"{f}.id"))
        if m["layer"] not in MAP_LAYERS:
            raise MetricCaseError(f"{f}.layer: expected one of {MAP_LAYERS}, got {m['layer']!r}")
        _rows(m["polygon"], f"{f}.polygon", 2, min_len=3)

    for i, lane_id in enumerate(_list(case["route_lane_ids"], "route_lane_ids")):
        _str(lane_id, f"route_lane_ids[{i}]")
    _rows(case["centerline"], "centerline", 3, min_len=2)

    tokens = set()
    for i, o in enumerate(_list(case["objects"], "objects")):
        f = f"objects[{i}]"
        _check_keys(o, f, ("track_token", "type", "length", "width", "height", "states"))
        tok = _str(o["track_token"], f"{f}.track_token")
        if tok in tokens:
            raise MetricCaseError(f"{f}.track_token: duplicate {tok!r}")
        tokens.add(tok)
        if o["type"] not in OBJECT_TYPES:
            raise MetricCaseError(f"{f}.type: expected one of {OBJECT_TYPES}, got {o['type']!r}")
        for k in ("length", "width", "height"):
            if _num(o[k], f"{f}.{k}") <= 0:
                raise MetricCaseError(f"{f}.{k}: expected > 0, got {o[k]!r}")
        _rows(o["states"], f"{f}.states", 6, min_len=1)
        last = -1
        for j, row in enumerate(o["states"]):
            step = row[0]
            if step != int(step) or not 0 <= step <= MAX_STEP or step <= last:
                raise MetricCaseError(
                    f"{f}.states[{j}][0]: step must be an integer in 0..{MAX_STEP}, strictly increasing; got {step!r}"
                )
            last = step

    for i, r in enumerate(_list(case["red_lights"], "red_lights")):
        f = f"red_lights[{i}]"
        _check_keys(r, f, ("lane_connector_id", "steps"))
        _str(r["lane_connector_id"], f"{f}.lane_connector_id")
        for j, s in enumerate(_list(r["steps"], f"{f}.steps")):
            if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= MAX_STEP:
                raise MetricCaseError(f"{f}.steps[{j}]: expected an integer in 0..{MAX_STEP}, got {s!r}")

    _rows(case["pdm_reference"], "pdm_reference", 3, exact_len=8)
    _rows(case["human_trajectory"], "human_trajectory", 3, exact_len=8)
    _rows(case["past_human"], "past_human", 8, min_len=1)
    times = [row[0] for row in case["past_human"]]
    if times[-1] > 0 or any(b <= a for a, b in zip(times[:-1], times[1:], strict=True)):
        raise MetricCaseError(f"past_human: times must be strictly increasing and <= 0, got {times}")


def read_cases(path: str | Path) -> list[dict]:
    """Read and validate a JSONL file of metric cases; errors name the file and the line."""
    path = Path(path)
    cases = []
    with path.open() as fh:
        for lineno, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                cases.append(validate_case(json.loads(line)))
            except (json.JSONDecodeError, MetricCaseError) as e:
                raise MetricCaseError(f"{path}:{lineno}: {e}") from None
    return cases


def read_cases_folder(folder: str | Path) -> dict[str, dict]:
    """``token -> case`` from every ``*.jsonl`` file of a metric-case folder, each case validated."""
    files = sorted(Path(folder).glob("*.jsonl"))
    if not files:
        raise FileNotFoundError(f"{folder}: no metric-case *.jsonl files")
    return {c["token"]: c for f in files for c in read_cases(f)}
