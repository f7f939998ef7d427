"""Property-based fuzzing (Hypothesis) of the answer parser, every reward and every scorer: model output never
raises, scores stay finite in [0, 1], and a parse takes bounded time.

"Handled" means: no exception, a typed result (an answer or a ParseFailure with a reason; a score in [0, 1]; a
scorer row that is either scored or rejected with a reason) and, for the parser, under 0.5 s.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from autodrive_p3.answer import MAX_CHARS, TAGS, P3Answer, ParseFailure, parse
from autodrive_p3.metrics import navsim_geometry as ng
from autodrive_p3.metrics import navsim_sim as sim
from autodrive_p3.metrics import open_loop, pdms
from autodrive_p3.rewards.functions import FormatReward, PerceptionReward, PlanningReward, PredictionReward
from tests.factories import straight_case

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Numbers a model can write: big ints (beyond the 4300-digit limit and float range), extreme floats, NaN / inf.
numbers = st.one_of(
    st.integers(),
    st.integers(min_value=10**300, max_value=10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([10**4000, -(10**309), 1e308, -1e20, 1e20, 5e-324]),
)
json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=8)),
    lambda inner: (
        st.lists(inner, max_size=6)
        | st.dictionaries(st.sampled_from(["bbox_2d", "label", "action", "x"]), inner, max_size=3)
    ),
    max_leaves=30,
)


def _dump(v) -> str:
    try:
        return json.dumps(v)
    except (ValueError, OverflowError):
        return str(v)


def _six(bodies: list[str]) -> str:
    return "\n".join(f"<{t}>{b}</{t}>" for t, b in zip(TAGS, bodies, strict=True))


answers = st.one_of(
    st.text(max_size=300),  # anything
    st.lists(st.one_of(st.text(max_size=20), json_values.map(_dump)), min_size=6, max_size=6).map(_six),
    st.builds(  # well-formed structure, hostile numbers
        lambda boxes, plan: _six(
            [
                "",
                _dump([{"bbox_2d": b, "label": "car"} for b in boxes]),
                "",
                _dump([{"bbox_2d": b, "action": "stop"} for b in boxes]),
                "",
                plan,
            ]
        ),
        st.lists(st.lists(numbers, min_size=4, max_size=4), max_size=3),
        st.lists(st.lists(numbers, min_size=2, max_size=2), min_size=6, max_size=6).map(_dump),
    ),
    st.sampled_from(
        [
            "<answer_planning>" + "1" * 5000 + "</answer_planning>",
            _six(["", "[]", "", "[]", "", "[[" + "9" * 5000 + ", 1]]"]),  # beyond the 4300-digit int limit
            _six(["", '[{"bbox_2d": [' + "9" * 400 + ', 0, 1, 1], "label": "car"}]', "", "[]", "", "[[0, 1]]"]),
            "[" * 100_000,
            "x" * (MAX_CHARS + 1),
        ]
    ),
)
chat_parts = st.fixed_dictionaries(
    {
        "type": st.sampled_from(["text", "image"]),
        "text": st.one_of(st.none(), st.text(max_size=10), st.lists(st.text(max_size=3)), st.integers()),
    }
)
completions = st.one_of(
    answers,
    answers.map(lambda t: [{"role": "assistant", "content": t}]),
    st.lists(chat_parts, max_size=3).map(lambda parts: [{"role": "assistant", "content": parts}]),
    st.one_of(st.none(), st.integers(), st.just([]), st.just([{"role": "assistant"}])),
)

COLUMNS = {
    "key_objects": [[{"label": "car", "bbox_2d": [10, 10, 50, 40], "action": "straight"}]],
    "future": [[[0.0, 1.0 * k] for k in range(1, 7)]],
}
REWARDS = [FormatReward(), PerceptionReward(), PredictionReward(), PlanningReward(), PlanningReward(format_gate=False)]


@FUZZ
@given(completions)
def test_parser_never_raises_and_is_bounded(tally, completion):
    t0 = time.perf_counter()
    try:
        result = parse(completion, n_waypoints=6)
        ok = isinstance(result, P3Answer | ParseFailure) and (result.ok or bool(result.reason))
    except Exception:  # noqa: BLE001 - counted, then failed below
        ok = False
    ok = ok and time.perf_counter() - t0 < 0.5
    tally("parser", ok)
    assert ok


@FUZZ
@given(completions)
def test_rewards_never_raise_and_stay_in_unit_range(tally, completion):
    ok = True
    for reward in REWARDS:
        try:
            (value,) = reward([completion], **COLUMNS)
            ok = ok and math.isfinite(value) and 0.0 <= value <= 1.0
        except Exception:  # noqa: BLE001
            ok = False
    tally("rewards", ok)
    assert ok


def test_a_3mb_answer_is_refused_fast(tally):
    text = _six(["", "[]", "", "[]", "", json.dumps([[0.0, 1.0]] * 6) + " " * 3_000_000])
    t0 = time.perf_counter()
    result = parse(text)
    tally("parser", result.reason == "too_long" and time.perf_counter() - t0 < 0.05)
    assert result.reason == "too_long" and time.perf_counter() - t0 < 0.05


trajectories = st.lists(
    st.lists(numbers.map(lambda v: float(v) if abs(v) < 1e308 else math.inf), min_size=2, max_size=2),
    min_size=6,
    max_size=6,
)


@FUZZ
@given(st.lists(trajectories, min_size=1, max_size=3))
def test_open_loop_rejects_bad_predictions_with_a_reason(tally, preds):
    pred = np.array(preds, dtype=np.float64)
    n = len(pred)
    gt = np.tile(np.array([[0.0, 1.0 * k] for k in range(1, 7)]), (n, 1, 1))
    occ = np.zeros((n, 6, 200, 200), dtype=bool)
    bad = [open_loop.trajectory_problem(p) for p in pred]
    try:
        if all(bad):
            with pytest.raises(ValueError, match="no valid prediction"):
                open_loop.evaluate(pred, gt, occ)
            ok = True
        else:
            out = open_loop.evaluate(pred, gt, occ)
            ok = out["n_rejected"] == sum(map(bool, bad)) and all(math.isfinite(out[f"l2_{t}s"]) for t in (1, 2, 3))
    except Exception:  # noqa: BLE001
        ok = False
    tally("open_loop.evaluate", ok)
    assert ok


CASE = straight_case("t", 5.0)
pose_values = st.one_of(
    st.floats(-30, 30), st.sampled_from([1e20, -1e20, 1e6, math.nan, math.inf, -math.inf, 1e4 + 1])
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.lists(pose_values, min_size=3, max_size=3), min_size=8, max_size=8), st.sampled_from(["v1", "v2"]))
def test_pdms_scores_or_rejects_every_trajectory(tally, poses, version):
    try:
        row = pdms.score(CASE, poses, version)
        why = sim.pose_problem(np.array(poses))
        ok = 0.0 <= row["score"] <= 1.0 and (row.get("rejected") == why) and (why is None or row["score"] == 0.0)
    except Exception:  # noqa: BLE001
        ok = False
    tally("pdms.score", ok)
    assert ok


@pytest.mark.parametrize("value", [1e20, -1e20, math.nan, math.inf, 1e8])
def test_sim_and_geometry_refuse_absurd_input_by_name(tally, value):
    poses = np.zeros((1, 8, 3))
    poses[0, 3, 0] = value
    with pytest.raises(ValueError, match="trajectory 0"):
        sim.simulate_poses(sim.initial_state(CASE["ego"]), poses)
    coords = np.zeros((1, 1, 5, 2))
    coords[0, 0, 2, 1] = value * 1e3
    with pytest.raises(ValueError, match="ego footprint"):
        ng.footprints(coords)
    tally("navsim_sim / navsim_geometry", True)


NAVSIM_COLUMNS = {"source": ["navsim"], "metric_ref": ["t"], "future": [[[0.0, 2.5 * k] for k in range(1, 9)]]}
navsim_plans = st.builds(
    lambda plan: _six(["", "[]", "", "[]", "", plan]),
    st.lists(st.lists(numbers, min_size=2, max_size=3), min_size=8, max_size=8).map(_dump),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(navsim_plans, completions))
def test_pdms_reward_never_raises(tally, completion):
    from autodrive_p3.rewards.functions import PdmsReward

    try:
        (value,) = PdmsReward(cases={"t": CASE}, version="v2")([completion], **NAVSIM_COLUMNS)
        ok = math.isfinite(value) and 0.0 <= value <= 1.0
    except Exception:  # noqa: BLE001
        ok = False
    tally("rewards (pdms)", ok)
    assert ok
