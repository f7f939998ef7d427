"""NAVSIM PDM scorer: hand-built scenes for every sub-metric at 0 / 0.5 / 1, EP rules, comfort bounds, human filter,
extended comfort, and invariants over random seeds. Scenes: tests/unit/metrics/pdms_scenes.py (straight road)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from autodrive_p3.metrics import navsim_sim as sim
from autodrive_p3.metrics import pdms
from autodrive_p3.metrics.navsim_comfort import comfort_checks_v1, extended_comfort, history_comfort
from tests.unit.metrics.pdms_scenes import Y0, base_case, obj, random_case, straight

T = 0.5 * np.arange(1, 9)
BRAKE = np.stack([np.where(T < 2.5, 10 * T - 2 * T**2, 12.5), 0 * T, 0 * T], axis=1)  # 10 m/s -> stop in 12.5 m
RED_C0 = [{"lane_connector_id": "C0", "steps": list(range(41))}]
CONE = {"kind": "TRAFFIC_CONE", "length": 0.5, "width": 0.5}

# (id, case, poses, version, expected sub-scores)
SCENES = [
    # NC
    (
        "parked car ahead: stopped track, at fault",
        base_case(objects=[obj("a", 20, Y0)]),
        straight(10),
        "v2",
        {"nc": 0.0, "score": 0.0},
    ),
    (
        "traffic cone ahead: static object, NC 0.5",
        base_case(objects=[obj("a", 20, Y0, **CONE)]),
        straight(10),
        "v2",
        {"nc": 0.5},
    ),
    (
        "slower car ahead: active front collision",
        base_case(objects=[obj("a", 15, Y0, 2.0)]),
        straight(10),
        "v1",
        {"nc": 0.0, "score": 0.0},
    ),
    (
        "stopped ego rear-ended: not at fault",
        base_case(0.0, objects=[obj("a", -15, Y0, 8.0)]),
        straight(0),
        "v2",
        {"nc": 1.0, "ttc": 1.0, "score": 1.0},
    ),
    (
        "moving ego rear-ended: not at fault",
        base_case(5.0, objects=[obj("a", -12, Y0, 15.0)]),
        straight(5),
        "v2",
        {"nc": 1.0},
    ),
    (
        "side-swiped while in one lane: not at fault",
        base_case(objects=[obj("a", -1, 1.75, 10, vy=-1)]),
        straight(10),
        "v2",
        {"nc": 1.0},
    ),
    (
        "side contact while straddling lanes: at fault",
        base_case(y=0.0, objects=[obj("a", -1, 3.5, 10, vy=-1)]),
        straight(10),
        "v2",
        {"nc": 0.0},
    ),
    # DAC
    ("veers off the road to the right", base_case(), straight(10, dy=-6), "v1", {"dac": 0.0, "ep": 0.0, "score": 0.0}),
    (
        "stays in lane",
        base_case(),
        straight(10),
        "v1",
        {"nc": 1, "dac": 1, "ddc": 1, "ep": 1, "ttc": 1, "comfort": 1, "score": 1},
    ),
    # DDC (v1: reported with weight 0; v2: multiplier)
    ("oncoming lane at 1.5 m/s: 1.65 m per second", base_case(1.5, y=5.25), straight(1.5), "v2", {"ddc": 1.0}),
    ("oncoming lane at 3 m/s: 3.3 m per second", base_case(3.0, y=5.25), straight(3.0), "v2", {"ddc": 0.5}),
    ("oncoming lane at 10 m/s: DDC 0", base_case(10.0, y=5.25), straight(10), "v2", {"ddc": 0.0, "score": 0.0}),
    (
        "oncoming lane at 10 m/s: v1 score ignores DDC",
        base_case(10.0, y=5.25),
        straight(10),
        "v1",
        {"ddc": 0.0, "score": 1.0},
    ),
    (
        "oncoming side of an intersection: counted in v1",
        base_case(3.0, x=93, y=5.25),
        straight(3.0),
        "v1",
        {"dac": 1.0, "ddc": 0.5},
    ),
    (
        "oncoming side of an intersection: not in v2",
        base_case(3.0, x=93, y=5.25),
        straight(3.0),
        "v2",
        {"dac": 1.0, "ddc": 1.0},
    ),
    # TLC
    (
        "enters a red on-route lane connector",
        base_case(x=60, red_lights=RED_C0),
        straight(10),
        "v2",
        {"tlc": 0.0, "score": 0.0},
    ),
    (
        "light red only before the ego gets there",
        base_case(x=60, red_lights=[{"lane_connector_id": "C0", "steps": [0, 1, 2, 3, 4, 5]}]),
        straight(10),
        "v2",
        {"tlc": 1.0, "score": 1.0},
    ),
    ("red light: v1 has no TLC", base_case(x=60, red_lights=RED_C0), straight(10), "v1", {"score": 1.0}),
    # TTC
    (
        "closing on a slower car: TTC 0 within 5 s (v1)",
        base_case(objects=[obj("a", 16, Y0, 8.0)]),
        straight(10),
        "v1",
        {"nc": 1.0, "ttc": 0.0, "score": 7 / 12},
    ),
    (
        "closing on a slower car: clear within 4 s (v2)",
        base_case(objects=[obj("a", 16, Y0, 8.0)]),
        straight(10),
        "v2",
        {"nc": 1.0, "ttc": 1.0},
    ),
    (
        "braking, stops 22 m short of a parked car: projection hits",
        base_case(objects=[obj("a", 22, Y0)]),
        BRAKE,
        "v2",
        {"nc": 1.0, "ttc": 0.0},
    ),
    (
        "braking, stops well short of a parked car",
        base_case(objects=[obj("a", 25, Y0)]),
        BRAKE,
        "v2",
        {"nc": 1.0, "ttc": 1.0},
    ),
    # LK
    ("0.4 m off the centreline for 4 s", base_case(y=Y0 + 0.4), straight(10), "v2", {"lk": 1.0}),
    ("0.7 m off the centreline for 4 s", base_case(y=Y0 + 0.7), straight(10), "v2", {"lk": 0.0, "score": 12 / 14}),
    (
        "0.7 m off for 1.8 s, then inside the intersection",
        base_case(5.0, x=80, y=Y0 + 0.7),
        straight(5),
        "v2",
        {"lk": 1.0},
    ),
    # comfort / HC on a hard stop from 10 m/s
    ("full stop from 10 m/s: uncomfortable (v1)", base_case(), straight(0), "v1", {"comfort": 0.0}),
    ("full stop from 10 m/s: history comfort 0 (v2)", base_case(), straight(0), "v2", {"hc": 0.0}),
]


@pytest.mark.parametrize("name,case,poses,version,expected", SCENES, ids=[s[0] for s in SCENES])
def test_scene(name, case, poses, version, expected):
    got = pdms.score(case, poses, version)
    assert tuple(got) == pdms.KEYS[version]
    assert {k: got[k] for k in expected} == pytest.approx(expected)


# Thresholds at their boundaries, scored end to end (docs/metrics.md §2.5): (id, case, poses, sub-metric, value)
BOUNDARIES = [
    # LK: the centre more than 0.5 m off the centreline (strict) for 20 steps (2 s) in a row
    ("LK 0.45 m off for 4 s: just inside", base_case(y=Y0 + 0.45), straight(10), "lk", 1.0),
    ("LK 0.5 m off for 4 s: at the bound, not more than", base_case(y=Y0 + 0.5), straight(10), "lk", 1.0),
    ("LK 0.55 m off for 4 s: just over", base_case(y=Y0 + 0.55), straight(10), "lk", 0.0),
    # LK duration: 0.7 m off at 5 m/s until the centre enters the intersection at x = 90 (steps there do not count)
    ("LK 19 steps off (1.9 s), then intersection", base_case(5.0, x=79.3, y=Y0 + 0.7), straight(5), "lk", 1.0),
    ("LK 20 steps off (2.0 s): at the bound, fails", base_case(5.0, x=78.8, y=Y0 + 0.7), straight(5), "lk", 0.0),
    ("LK 21 steps off (2.1 s)", base_case(5.0, x=78.3, y=Y0 + 0.7), straight(5), "lk", 0.0),
    # DDC: the worst 1 s window (11 step lengths: 1.1 v in the oncoming lane) below 2 m -> 1, below 6 m -> 0.5
    ("DDC 1.98 m against traffic: just under 2 m", base_case(1.8, y=5.25), straight(1.8), "ddc", 1.0),
    ("DDC 2.002 m: just over 2 m", base_case(1.82, y=5.25), straight(1.82), "ddc", 0.5),
    ("DDC 5.995 m: just under 6 m", base_case(5.45, y=5.25), straight(5.45), "ddc", 0.5),
    ("DDC 6.05 m: just over 6 m", base_case(5.5, y=5.25), straight(5.5), "ddc", 0.0),
    # DAC and the ego box (Pacifica, 2.297 m wide): the right corners 1.1485 m right of the rear axle, the road's
    # right edge at y = -3.5; containment is strict, so a corner on the edge is off the drivable area
    ("DAC right corners 1 cm inside the edge", base_case(y=-3.5 + 2.297 / 2 + 0.01), straight(10), "dac", 1.0),
    ("DAC right corners on the edge: off-road", base_case(y=-3.5 + 2.297 / 2), straight(10), "dac", 0.0),
    ("DAC right corners 1 cm over the edge", base_case(y=-3.5 + 2.297 / 2 - 0.01), straight(10), "dac", 0.0),
]


@pytest.mark.parametrize("name,case,poses,key,value", BOUNDARIES, ids=[b[0] for b in BOUNDARIES])
def test_threshold_boundary(name, case, poses, key, value):
    assert pdms.score(case, poses, "v2")[key] == value


# DDC exactly at a bound: no speed simulates to exactly 2 m or 6 m robustly, so the bound is moved onto the
# scene's measured worst window instead (the comparison is strict: a window of exactly the bound is not under it).
DDC_AT = [
    ("DDC_COMPLIANCE", 1.82, 0.5),  # worst window == the compliance bound: 0.5, not 1
    ("DDC_VIOLATION", 5.45, 0.0),  # worst window == the violation bound: 0, not 0.5
]


@pytest.mark.parametrize(("bound", "v", "ddc"), DDC_AT)
def test_ddc_at_bound(monkeypatch, bound, v, ddc):
    case = base_case(v, y=5.25)
    worst = {"DDC_COMPLIANCE": 2.002, "DDC_VIOLATION": 5.995}[bound]  # 1.1 v, as in BOUNDARIES
    geom = pdms.geometry(case)
    states = pdms.simulated_states(case, straight(v))[None]
    measured = _ddc_worst(geom, states)
    assert measured == pytest.approx(worst, abs=1e-9)
    monkeypatch.setattr(pdms, bound, measured)
    assert pdms.score(case, straight(v), "v2")["ddc"] == ddc


def _ddc_worst(geom, states) -> float:
    """The worst 1 s oncoming distance of one simulated trajectory (v2: outside intersections)."""
    from autodrive_p3.metrics import navsim_geometry as ng

    coords = ng.ego_coords(states)
    areas = ng.ego_areas(geom, states, coords)
    step = np.linalg.norm(np.diff(coords[0, :, 4], axis=0), axis=-1)
    onc = np.where((areas.oncoming & ~areas.centre_in_intersection)[0, 1:], step, 0.0)
    csum = np.concatenate([[0.0, 0.0], np.cumsum(onc)])
    return float(max(csum[i + 1] - csum[max(0, i - pdms.DDC_WINDOW)] for i in range(len(csum) - 1)))


# EC pairs frames of one log at most 0.55 s apart (navsim infer_start_adjacent_mapping): (gap s, paired)
EC_GAPS = [
    (0.54, True),  # just under 0.55 s
    (0.55, True),  # at the bound: paired (<=)
    (0.56, False),  # just over: no previous frame
]


@pytest.mark.parametrize(("gap", "paired"), EC_GAPS)
def test_extended_comfort_gap_boundary(gap, paired):
    frames = [base_case(token="a", log_name="log", timestamp=0.0), base_case(token="b", log_name="log", timestamp=gap)]
    assert ("b" in pdms.previous_frames(frames)) is paired


# EP from hand-set sub-scores: (version, pred raw progress, pred multiplicative, ref raw, ref multiplicative, EP)
EP_CASES = [
    ("v1", 20.0, 1.0, 40.0, 1.0, 0.5),  # half the reference's progress
    ("v1", 40.0, 1.0, 20.0, 1.0, 1.0),  # better than the reference: normalised by itself
    ("v1", 20.0, 0.5, 40.0, 1.0, 0.25),  # v1 masks the numerator by NC*DAC
    ("v1", 20.0, 1.0, 40.0, 0.0, 1.0),  # a failing reference does not count
    ("v1", 3.0, 1.0, 4.0, 1.0, 1.0),  # best progress under 5 m: EP 1
    ("v1", 3.0, 0.0, 4.0, 1.0, 0.0),  # ... but 0 for a failing proposal in v1
    ("v1", 30.0, 0.0, 40.0, 1.0, 0.0),  # failing proposal above the threshold: masked to 0
    ("v2", 30.0, 0.0, 40.0, 1.0, 0.75),  # v2 keeps the unmasked numerator
    ("v2", 3.0, 0.0, 4.0, 1.0, 1.0),  # v2 under 5 m: 1 even when failing
    ("v2", 60.0, 0.0, 40.0, 1.0, 1.0),  # v2 clips at 1
    ("v2", 5.0, 1.0, 5.0, 1.0, 1.0),  # exactly 5 m is not above the threshold
    # the 5 m threshold on the best progress, the candidate at half the reference
    ("v2", 2.5, 1.0, 4.99, 1.0, 1.0),  # best 4.99 m: just under, EP 1
    ("v2", 2.5, 1.0, 5.0, 1.0, 1.0),  # best 5 m exactly: not above (strict), EP 1
    ("v2", 2.5, 1.0, 5.01, 1.0, 2.5 / 5.01),  # best 5.01 m: just above, normalised
    ("v1", 2.5, 1.0, 4.99, 1.0, 1.0),  # v1, just under
    ("v1", 2.5, 1.0, 5.0, 1.0, 1.0),  # v1, at: not above
    ("v1", 2.5, 1.0, 5.01, 1.0, 2.5 / 5.01),  # v1, just above
    ("v1", 2.5, 0.0, 5.0, 1.0, 0.0),  # v1, at, failing proposal: 0 (the under-threshold rule)
]


@pytest.mark.parametrize("version,raw,mult,ref_raw,ref_mult,ep", EP_CASES)
def test_ep_rules(version, raw, mult, ref_raw, ref_mult, ep):
    names = pdms.MULTIPLICATIVE[version]
    sub = {k: np.array([1.0]) for k in pdms.KEYS[version] if k not in ("ep", "score")}
    sub[names[0]] = np.array([mult])
    sub["progress"] = np.array([raw])
    ref = {k: 1.0 for k in names} | {names[0]: ref_mult, "progress": ref_raw}
    assert pdms._finalise(sub, ref, 0, version)["ep"] == pytest.approx(ep)


ONES = {"v1": dict.fromkeys(pdms.KEYS["v1"], 1.0), "v2": dict.fromkeys(pdms.KEYS["v2"], 1.0)}
# The weighted average (docs/metrics.md §2.1) with one sub-metric set: (version, changes, EC or None, score)
WEIGHT_CASES = [
    ("v1", {"ep": 0.0}, None, 7 / 12),  # v1 EP weight 5 of 12
    ("v1", {"ttc": 0.0}, None, 7 / 12),  # v1 TTC weight 5 of 12
    ("v1", {"comfort": 0.0}, None, 10 / 12),  # v1 comfort weight 2 of 12
    ("v1", {"ddc": 0.0}, None, 1.0),  # v1 DDC is reported with weight 0, not a multiplier
    ("v1", {"dac": 0.5}, None, 0.5),  # NC and DAC multiply
    ("v2", {"ep": 0.0}, None, 9 / 14),  # v2 EP weight 5 of 14 without EC
    ("v2", {"lk": 0.0}, None, 12 / 14),  # v2 LK weight 2 of 14
    ("v2", {"hc": 0.0}, None, 12 / 14),  # v2 HC weight 2 of 14
    ("v2", {"ddc": 0.5, "tlc": 1.0}, None, 0.5),  # DDC multiplies in v2
    ("v2", {}, 0.0, 14 / 16),  # EC 0 with its weight 2: 14 of 16
    ("v2", {}, 1.0, 1.0),  # EC 1: 16 of 16
    ("v2", {"ttc": 0.0}, 1.0, 11 / 16),  # TTC 0, EC 1: (5 + 2 + 2 + 2) / 16
    ("v2", {"ttc": 0.0}, 0.0, 9 / 16),  # TTC 0, EC 0: (5 + 2 + 2) / 16
    ("v2", {"ttc": 0.0}, math.nan, 9 / 14),  # no previous frame: EC's weight is dropped
]


@pytest.mark.parametrize(("version", "changes", "ec", "expected"), WEIGHT_CASES)
def test_score_weights(version, changes, ec, expected):
    assert pdms._combine(ONES[version] | changes, version, ec) == pytest.approx(expected, abs=1e-12)


def test_ep_scenes_and_threshold():
    slow = base_case(0.0, pdm_reference=straight(1.0))  # the reference creeps ~4 m: under the 5 m threshold
    assert pdms.score(slow, straight(0.5), "v2")["ep"] == 1.0
    ref_8m = base_case(0.0, pdm_reference=straight(2.0))  # the reference moves ~8 m, the candidate half of it
    half = pdms.score(ref_8m, straight(1.0), "v2")["ep"]
    assert 0.4 < half < 0.6
    assert pdms.score(ref_8m, straight(3.0), "v2")["ep"] == 1.0  # beats the reference


def _states(**cols) -> np.ndarray:
    s = np.zeros((1, 41, 11))
    for k, v in cols.items():
        s[0, :, {"ax": sim.AX, "ay": sim.AY, "h": sim.H}[k]] = v
    return s


_t = np.arange(41) * 0.1
_alt = (-1.0) ** np.arange(41)
# checks: lon accel, lat accel, jerk, lon jerk, yaw accel, yaw rate
COMFORT = [
    ("lon accel 2.3 inside", _states(ax=2.3), [1, 1, 1, 1, 1, 1]),
    ("lon accel 2.5 over 2.40", _states(ax=2.5), [0, 1, 1, 1, 1, 1]),
    ("braking -4.0 inside", _states(ax=-4.0), [1, 1, 1, 1, 1, 1]),
    ("braking -4.1 under -4.05", _states(ax=-4.1), [0, 1, 1, 1, 1, 1]),
    ("lat accel 4.8 inside", _states(ay=4.8), [1, 1, 1, 1, 1, 1]),
    ("lat accel 5.0 over 4.89", _states(ay=5.0), [1, 0, 1, 1, 1, 1]),
    ("parabolic ax: lon jerk 5.6 over 4.13", _states(ax=1.4 * (_t - 2) ** 2 - 3.5), [1, 1, 1, 0, 1, 1]),
    ("alternating ay, |a| ramp 7/s: jerk inside", _states(ay=_alt * 7 * _t), [1, 1, 1, 1, 1, 1]),
    ("alternating ay, |a| ramp 9/s: jerk over 8.37", _states(ay=_alt * 9 * _t), [1, 1, 0, 1, 1, 1]),
    ("yaw rate 0.9 inside", _states(h=0.9 * _t), [1, 1, 1, 1, 1, 1]),
    ("yaw rate 1.0 over 0.95", _states(h=1.0 * _t), [1, 1, 1, 1, 1, 0]),
    (
        "yaw accel 3 for 0.3 s: over 1.93",
        _states(h=np.where(_t < 2, 0, 1.5 * np.minimum(_t - 2, 0.3) ** 2 + 0.9 * np.maximum(_t - 2.3, 0))),
        [1, 1, 1, 1, 0, 1],
    ),
]


@pytest.mark.parametrize("name,states,expected", COMFORT, ids=[c[0] for c in COMFORT])
def test_comfort_bounds(name, states, expected):
    assert comfort_checks_v1(states).astype(int).tolist() == [expected]


def test_history_comfort_uses_the_past():
    case = base_case()
    assert pdms.score(case, straight(10), "v2")["hc"] == 1.0
    # the logged past braked at -6 m/s^2: uncomfortable whatever the plan
    past = [[t, 10 * t, Y0, 0.0, 10.0, 0.0, -6.0 if t < 0 else 0.0, 0.0] for t in (-1.5, -1.0, -0.5, 0.0)]
    assert pdms.score(base_case(past_human=past), straight(10), "v2")["hc"] == 0.0
    states = sim.simulate_poses(sim.initial_state(case["ego"]), np.array([straight(10)]))
    assert history_comfort(np.zeros((0, 11)), states).tolist() == [1.0]


# human penalty filter (v2): (id, case, poses, expected without filter, expected with filter)
HUMAN = [
    (
        "human drove off-road too: DAC, DDC, LK flip to 1",
        base_case(human_trajectory=straight(10, dy=-6)),
        straight(10, dy=-6),
        {"dac": 0.0, "ddc": 0.0, "lk": 0.0, "score": 0.0},
        {"dac": 1.0, "ddc": 1.0, "lk": 1.0, "nc": 1.0, "tlc": 1.0},
    ),
    ("clean human: nothing changes", base_case(), straight(10, dy=-6), {"dac": 0.0}, {"dac": 0.0, "score": 0.0}),
    (
        "human hit the cone too: 0.5 is not filtered",
        base_case(objects=[obj("a", 20, Y0, **CONE)]),
        straight(10),
        {"nc": 0.5},
        {"nc": 0.5},
    ),
    (
        "human ran the red light: TLC flips",
        base_case(x=60, red_lights=RED_C0),
        straight(10),
        {"tlc": 0.0},
        {"tlc": 1.0, "score": 1.0},
    ),
    (
        "synthetic scene: no filter",
        base_case(scene_type="SYNTHETIC", human_trajectory=straight(10, dy=-6)),
        straight(10, dy=-6),
        {"dac": 0.0},
        {"dac": 0.0, "score": 0.0},
    ),
]


@pytest.mark.parametrize("name,case,poses,plain,filtered", HUMAN, ids=[h[0] for h in HUMAN])
def test_human_penalty_filter(name, case, poses, plain, filtered):
    off = pdms.score(case, poses, "v2")
    on = pdms.score(case, poses, "v2", human_penalty_filter=True)
    assert {k: off[k] for k in plain} == pytest.approx(plain)
    assert {k: on[k] for k in filtered} == pytest.approx(filtered)
    mult = np.prod([on[k] for k in pdms.MULTIPLICATIVE["v2"]])  # the final score is recomputed (navsim 359c7f7)
    assert on["score"] == pytest.approx(mult * (5 * on["ep"] + 5 * on["ttc"] + 2 * on["lk"] + 2 * on["hc"]) / 14)


def test_human_filter_is_v2_only():
    with pytest.raises(ValueError, match="v2 only"):
        pdms.score(base_case(), straight(10), "v1", human_penalty_filter=True)


def _arc(v: float, radius: float) -> list[list[float]]:
    th = v * T / radius
    return np.stack([radius * np.sin(th), radius * (1 - np.cos(th)), th], axis=1).tolist()


def test_extended_comfort_and_aggregation():
    first = base_case(token="f0", log_name="log", timestamp=100.0)
    second = base_case(token="f1", x=5.0, log_name="log", timestamp=100.5)
    other = base_case(token="g0", log_name="other", timestamp=100.5)
    rows = pdms.score_dataset([first, second, other], {"f0": straight(10), "f1": straight(10), "g0": straight(10)})
    ec = {r["token"]: r["ec"] for r in rows}
    assert math.isnan(ec["f0"]) and ec["f1"] == 1.0 and math.isnan(ec["g0"])  # only f1 has a previous frame
    assert all(r["score"] == 1.0 for r in rows)
    rows = pdms.score_dataset([first, second], {"f0": straight(10), "f1": _arc(10, 25)})  # f1 swerves
    f1 = rows[1]
    assert f1["ec"] == 0.0
    expected = (5 * f1["ep"] + 5 * f1["ttc"] + 2 * f1["lk"] + 2 * f1["hc"]) / 16  # EC weight kept, value 0
    assert f1["score"] == pytest.approx(np.prod([f1[k] for k in ("nc", "dac", "ddc", "tlc")]) * expected)
    agg = pdms.aggregate(rows)
    assert agg["ec"] == 0.0 and agg["n"] == 2 and agg["score"] == pytest.approx((rows[0]["score"] + f1["score"]) / 2)
    with pytest.raises(ValueError, match="0.55"):
        extended_comfort(np.zeros((41, 11)), np.zeros((41, 11)), 1.0)


def test_extended_comfort_weight_end_to_end():
    # the next frame's plan speeds up from 10 to 12 m/s: every sub-metric 1 but EC 0, so the score is 14 / 16
    first = base_case(token="f0", log_name="log", timestamp=100.0)
    second = base_case(token="f1", x=5.0, log_name="log", timestamp=100.5)
    f1 = pdms.score_dataset([first, second], {"f0": straight(10), "f1": straight(12)})[1]
    assert f1["ec"] == 0.0 and all(f1[k] == 1.0 for k in pdms.KEYS["v2"] if k != "score")
    assert f1["score"] == pytest.approx(14 / 16, abs=1e-12)


def _literal_lateral(x0, v, kappa):
    """navsim's lateral LQR written as its 10-step 3x3 matrix products (the slow form), for one proposal."""
    a_mat, b_vec, g_vec = np.eye(3), np.zeros(3), np.zeros(3)
    for vk, kk in zip(v, kappa, strict=True):
        m = np.eye(3)
        m[0, 1], m[1, 2] = vk * sim.DT, vk * sim.DT / sim.WHEEL_BASE
        a_mat, b_vec = m @ a_mat, m @ b_vec + np.array([0, 0, sim.DT])
        g_vec = m @ g_vec + np.array([0, -vk * kk * sim.DT, 0])
    err = a_mat @ x0 + g_vec
    err[1:] = np.arctan2(np.sin(err[1:]), np.cos(err[1:]))
    q = np.diag(sim.Q_LAT)
    return -(b_vec @ q @ err) / (b_vec @ q @ b_vec + sim.R_LAT)


def test_lateral_closed_form_equals_matrix_products():
    rng = np.random.default_rng(0)
    for _ in range(50):
        x0 = rng.normal(size=3) * [1.0, 0.3, 0.2]
        v0, c = rng.uniform(0, 20), rng.uniform(-0.5, 0.3)
        kappa = rng.normal(size=10) * 0.05
        v = v0 + c * np.arange(10)
        sums = sim.KAPPA_WEIGHTS @ kappa
        got = sim.lateral_command(*x0, v0, c, *sums)
        assert got == pytest.approx(_literal_lateral(x0, v, kappa), rel=1e-9, abs=1e-12)


def test_profile_fit_matches_pseudo_inverse():
    poses = sim.interpolate_poses(np.zeros(11), sim.relative_to_global(np.zeros(3), random_case(3)[1][None]))
    vel, curv = sim._fit_profiles(poses)
    m = 40  # the velocity fit of the reference, with pinv, for one proposal
    d = np.diff(poses[0, :, :2], axis=0).reshape(-1)
    a = np.zeros((2 * m, m))
    for i in range(m):
        for r, f in ((2 * i, np.cos), (2 * i + 1, np.sin)):
            a[r, 0] = f(poses[0, i, 2]) * sim.DT
            a[r, 1 : i + 1] = f(poses[0, i, 2]) * sim.DT**2
    r_mat = np.zeros((m - 2, m))
    for i in range(m - 2):  # navsim's banded matrix: the -1 band overwrites the +1 band except in the last row
        r_mat[i, i + 1] = -1
    r_mat[-1, -1] = 1
    x = np.linalg.pinv(a.T @ a + sim.JERK_PENALTY * r_mat.T @ r_mat) @ a.T @ d
    np.testing.assert_allclose(vel[0], x[0] + np.concatenate([[0], np.cumsum(x[1:] * sim.DT)]), atol=1e-8)
    assert np.isfinite(curv).all()


def test_profile_fit_matches_navsim_on_a_sharp_turn():
    # values printed by navsim's get_velocity_curvature_profiles_with_derivatives_from_poses on these 41 poses (the
    # textbook jerk matrix gives v0 = 1.11 here: navsim's fit is a ridge on the accelerations, see jerk_regulariser)
    rel = np.array([[0.475 * k, 3.34 * k, 1.43] for k in range(1, 9)])  # heading jumps to 1.43 rad in 0.5 s
    vel, curv = sim._fit_profiles(sim.interpolate_poses(np.zeros(11), rel[None]))
    assert vel[0, 0] == pytest.approx(1.9807295673378817, abs=1e-9)
    assert vel[0, -1] == pytest.approx(6.747213488606531, abs=1e-9)
    assert curv[0, 0] == pytest.approx(0.633007065583201, abs=1e-9)


def test_simulation_tracks_a_constant_speed_reference():
    init = sim.initial_state(base_case()["ego"])
    states = sim.simulate_poses(init, np.array([straight(10)]))[0]
    np.testing.assert_allclose(states[:, sim.X], 10 * 0.1 * np.arange(41), atol=1e-6)
    np.testing.assert_allclose(states[:, sim.VX], 10.0, atol=1e-6)
    assert np.all(states[:, sim.VY] == 0) and np.all(states[1:, sim.AY] == 0)  # kinematic bicycle


@pytest.mark.parametrize("seed", range(12))
def test_invariants_over_seeds(seed):
    case, poses = random_case(seed)
    for version in ("v1", "v2"):
        got = pdms.score(case, poses, version)
        assert tuple(got) == pdms.KEYS[version] and all(0.0 <= x <= 1.0 for x in got.values())
        assert got["nc"] in (0.0, 0.5, 1.0) and got["ddc"] in (0.0, 0.5, 1.0)
        w = pdms.WEIGHTS[version]
        mult = np.prod([got[k] for k in pdms.MULTIPLICATIVE[version]])
        assert got["score"] == pytest.approx(mult * sum(w[k] * got[k] for k in w) / sum(w.values()))
        # the reference scored as the candidate: EP 1 whenever it passes (v1: 0 when its NC * DAC is 0)
        ref = pdms.score(case, case["pdm_reference"], version)
        ref_mult = np.prod([ref[k] for k in pdms.MULTIPLICATIVE["v1"]])
        assert ref["ep"] == (1.0 if version == "v2" or ref_mult > 0 else 0.0)
        # batching and caching change nothing; a fresh copy of the case gives the same numbers
        again = pdms.score_many(case, [poses, case["pdm_reference"]], version)
        assert again == [pytest.approx(got, abs=1e-9), pytest.approx(ref, abs=1e-9)]
        assert pdms.score(copy.deepcopy(case), poses, version) == got
        # with the filter, no sub-score gets worse
        if version == "v2":
            filt = pdms.score(case, poses, version, human_penalty_filter=True)
            assert all(filt[k] >= got[k] for k in got)


def test_bad_poses_and_version():
    with pytest.raises(ValueError, match=r"\(8, 3\)"):
        pdms.score(base_case(), [[0.0, 0.0]] * 8)
    with pytest.raises(ValueError, match="version"):
        pdms.score(base_case(), straight(10), "v3")


def _plain_simulation(init, ref):
    """The tracker + bicycle loop written plainly (numpy, matrix-product lateral LQR), for one proposal."""
    vel, curv = sim._fit_profiles(ref[None])
    vel, curv = vel[0], curv[0]
    s, out = init.copy(), [init.copy()]
    for i in range(40):
        r_idx = min(i + 10, len(vel) - 1)
        kappa = np.array([curv[min(i + k, r_idx)] for k in range(10)])
        v0, v_ref = s[sim.VX], vel[r_idx]
        if v_ref <= 0.2 and v0 <= 0.2:
            acc_cmd, rate_cmd = -0.5 * (v0 - v_ref), 0.0
        else:
            acc_cmd = -1.0 * 10.0 * (v0 - v_ref) / (1.0 * 10.0 * 1.0 + 1.0)
            dx, dy, rh = s[0] - ref[i, 0], s[1] - ref[i, 1], ref[i, 2]
            x0 = np.array([-dx * np.sin(rh) + dy * np.cos(rh), np.arctan2(np.sin(s[2] - rh), np.cos(s[2] - rh)), s[7]])
            rate_cmd = _literal_lateral(x0, v0 + acc_cmd * 0.1 * np.arange(10), kappa)
        n = s.copy()
        acc = 0.1 / 0.3 * (acc_cmd - s[sim.AX]) + s[sim.AX]
        rate = (0.1 / 0.15 * (0.1 * rate_cmd) + s[7] - s[7]) / 0.1
        n[0], n[1] = s[0] + v0 * np.cos(s[2]) * 0.1, s[1] + v0 * np.sin(s[2]) * 0.1
        n[2] = sim.wrap(s[2] + v0 * np.tan(s[7]) / sim.WHEEL_BASE * 0.1)
        n[3], n[4], n[5], n[6] = v0 + acc * 0.1, 0.0, acc, 0.0
        n[7] = np.clip(s[7] + rate * 0.1, -np.pi / 3, np.pi / 3)
        n[8], n[9] = rate, n[3] * np.tan(n[7]) / sim.WHEEL_BASE
        n[10] = (n[9] - s[9]) / 0.1
        out.append(n)
        s = n
    return np.array(out)


@pytest.mark.parametrize("seed", range(4))
def test_simulation_equals_plain_loop(seed):
    case, poses = random_case(seed)
    case["ego"].update(ax=0.7, ay=0.2, tire_angle=0.03, yaw_rate=0.02)
    init = sim.initial_state(case["ego"])
    ref = sim.interpolate_poses(init, sim.relative_to_global(init[:3], poses[None]))
    np.testing.assert_allclose(sim.simulate(init, ref)[0], _plain_simulation(init, ref[0]), atol=1e-9)


@pytest.mark.parametrize("value", [1e20, -1e20, math.nan, math.inf])  # 1e20 raised LinAlgError / GEOSException
def test_absurd_or_non_finite_trajectories_score_zero_with_a_reason(value):
    case = base_case()
    poses = np.array(case["pdm_reference"], dtype=np.float64)
    bad = poses.copy()
    bad[4, 0] = value
    good, rejected = pdms.score_many(case, [poses, bad], "v2")
    assert good["score"] > 0 and "rejected" not in good
    assert rejected["score"] == 0.0 and rejected["rejected"]
    assert pdms.aggregate([{"token": "a", **good}, {"token": "b", **rejected}])["n_rejected"] == 1.0
