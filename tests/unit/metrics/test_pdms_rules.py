"""NAVSIM PDM scorer: the collision and TTC classification rules at their bounds, the relative angle they use, and
the rules no scene of test_pdms.py reached (docs/metrics.md §2.5, §2.7; docs/mutation.md, metrics/pdms.py).

Most scenes here are v1 with an object listed at step 0 only, touching the ego at t0 (v1 keeps such tracks; v2
removes them): its one collision / TTC candidate is the ego's initial state (the case's ego, exactly) against the
object's listed box, so the speed and the angle that decide it are the ones written in the case.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from autodrive_p3.metrics import pdms
from tests.unit.metrics.pdms_scenes import Y0, base_case, obj, straight

T = 0.5 * np.arange(1, 9)


def _t0_case(v: float, objects: list, y: float = Y0) -> dict:
    return base_case(v, y=y, objects=objects)


def _ego0(case: dict) -> np.ndarray:
    e = case["ego"]
    return np.array([e["x"], e["y"], e["heading"]])


# nuPlan get_agent_relative_angle: arccos of the dot product of the heading and the unit vector to the point,
# NaN where that is undefined (np.arccos of a dot product rounded beyond +-1, or of 0 / 0).
ANGLES = [
    ("ahead, ego away from the origin", (10.0, -1.75, 0.0), (20.0, -1.75), 0.0),
    ("behind, ego away from the origin", (10.0, -1.75, 0.0), (5.0, -1.75), math.pi),
    ("exactly behind: the dot product is -1", (0.0, 0.0, 0.0), (-3.0, 0.0), math.pi),
    ("to the left", (10.0, -1.75, 0.0), (10.0, 3.25), math.pi / 2),
    ("ahead of a turned ego", (3.0, 7.0, math.pi / 2), (3.0, 9.0), 0.0),
    ("45 degrees left of a turned ego", (2.0, -3.0, 0.5), (2.0 + math.cos(1.285), -3.0 + math.sin(1.285)), 0.785),
    (
        "135 degrees right of a turned ego",
        (-4.0, 6.0, -2.0),
        (-4.0 + 2 * math.cos(-2.0 - 2.356), 6.0 + 2 * math.sin(-4.356)),
        2.356,
    ),
    ("a point 1 m away", (0.0, 0.0, 0.0), (1.0, 0.0), 0.0),
    ("a point 1 m away, left", (0.0, 0.0, 0.0), (0.0, 1.0), math.pi / 2),
]


@pytest.mark.parametrize(("name", "ego", "point", "angle"), ANGLES, ids=[a[0] for a in ANGLES])
def test_relative_angle(name, ego, point, angle):
    assert pdms._angle(np.array(ego), np.array(point)) == pytest.approx(angle, abs=1e-9)


def test_relative_angle_undefined_is_nan():
    assert math.isnan(pdms._angle(np.array([5.0, 5.0, 0.3]), np.array([5.0, 5.0])))  # the point is the ego
    # heading 0.003 rad, the point 5 m along it: cos * x / n + sin * y / n rounds to 1 + 2**-52, and so does
    # nuPlan's np.dot; np.arccos of it is NaN, not 0
    along = np.array([4.999977500016875, 0.014999977500010125])
    assert math.isnan(pdms._angle(np.array([0.0, 0.0, 0.003]), along))
    assert math.isnan(pdms._angle(np.array([0.0, 0.0, 0.003]), -along))  # -1 - 2**-52: NaN, not pi


# NC: "ego speed <= 0.05 -> STOPPED_EGO" (never at fault), else a parked car (a stopped track) is at fault
@pytest.mark.parametrize(("v", "nc"), [(0.04, 1.0), (0.05, 1.0), (0.0501, 0.0)])
def test_stopped_ego_bound(v, nc):
    case = _t0_case(v, [obj("parked", 5.0, Y0, steps=[0])])  # overlaps the ego's front at t0 only
    assert pdms.score(case, straight(v), "v1")["nc"] == nc


# TTC skips the times at which the ego is slower than 5e-3 m/s (strict): a box ahead, touching the ego at t0 only
@pytest.mark.parametrize(("v", "ttc"), [(0.004, 1.0), (0.005, 0.0), (0.006, 0.0)])
def test_ttc_stopped_ego_bound(v, ttc):
    case = _t0_case(v, [obj("ahead", 5.0, Y0, vx=v, steps=[0])])
    assert pdms.score(case, straight(v), "v1")["ttc"] == ttc


def test_ttc_checks_t0():
    # a 1 x 1 m box over the middle of the front bumper at t0 only: TTC's first time (t = 0, offset 0) sees it;
    # the box does not reach the front-left corner
    case = _t0_case(10.0, [obj("ahead", 4.3, Y0, vx=10.0, steps=[0], length=1.0, width=1.0)])
    got = pdms.score(case, straight(10), "v1")
    assert got["ttc"] == 0.0 and got["nc"] == 0.0  # an active front collision too


def _behind_left(dx: float) -> dict:
    # the ego straddles L0 / L1 (multiple lanes: a lateral contact is at fault); a moving car behind-left of the
    # rear axle, overlapping the ego's rear left at t0 only
    return _t0_case(10.0, [obj("car", dx, 1.0, vx=10.0, steps=[0])], y=0.0)


def test_rear_angle_bound(monkeypatch):
    # 150.9 degrees: behind, so neither an at-fault collision nor a TTC infraction
    case = _behind_left(-1.8)
    assert pdms.score(case, straight(10), "v1")["nc"] == 1.0
    assert pdms.score(case, straight(10), "v1")["ttc"] == 1.0
    # 149.0 degrees: a lateral contact while straddling lanes: at fault, and a TTC infraction (risky, not behind)
    case = _behind_left(-1.664)
    got = pdms.score(case, straight(10), "v1")
    assert (got["nc"], got["ttc"]) == (0.0, 0.0)
    # exactly at the bound (moved onto this case's angle): "behind" is strict (> 150 degrees), so the same
    case = _behind_left(-1.8)
    monkeypatch.setattr(pdms, "BEHIND", pdms._angle(_ego0(case), np.array([-1.8, 1.0])))
    got = pdms.score(case, straight(10), "v1")
    assert (got["nc"], got["ttc"]) == (0.0, 0.0)


def _ahead_left(dy: float) -> dict:
    # the ego in its lane; a car ahead-left of the rear axle (3 m ahead), overlapping the ego at t0 only
    return _t0_case(10.0, [obj("car", 3.0, Y0 + dy, vx=10.0, steps=[0])])


def test_ahead_angle_bound(monkeypatch):
    assert pdms.score(_ahead_left(1.6), straight(10), "v1")["ttc"] == 0.0  # 28.1 degrees: ahead
    assert pdms.score(_ahead_left(1.8), straight(10), "v1")["ttc"] == 1.0  # 31.0 degrees: not ahead, ego in lane
    case = _ahead_left(1.8)
    monkeypatch.setattr(pdms, "AHEAD", pdms._angle(_ego0(case), np.array([3.0, Y0 + 1.8])))
    assert pdms.score(case, straight(10), "v1")["ttc"] == 1.0  # at the bound: "ahead" is strict (< 30 degrees)


def _side_mover(x: float) -> list:
    # a car 1.4 m ahead of the rear axle in the left lane, driving into the ego's side at 1 m/s while the ego
    # does 2 m/s: the first TTC contact (t = 0.5 s, 0.9 s ahead) is at 79 degrees, beside the ego
    return [obj("side", x + 1.4, Y0 + 3.5, vx=0.0, vy=-1.0)]


def test_lateral_ttc_contact():
    # in one lane, outside intersections: not risky, so the track goes on the ignore list
    assert pdms.score(base_case(2.0, objects=_side_mover(0.0)), straight(2), "v2")["ttc"] == 1.0
    # the rear axle inside the intersection (x 90..110), one lane connector, on the drivable area: risky
    case = base_case(2.0, x=92.0, objects=_side_mover(92.0))
    assert pdms.score(case, straight(2), "v2")["ttc"] == 0.0


def test_ttc_ignore_list_is_per_track():
    # a car from behind at 8 m/s reaches the 2 m/s ego first behind its rear axle (not at fault, not a TTC
    # infraction: ignored from then on, even once it is ahead); a parked car 11 m ahead is a TTC infraction
    from_behind = obj("fast", -8.0, Y0, vx=8.0)
    assert pdms.score(base_case(2.0, objects=[from_behind]), straight(2), "v2")["ttc"] == 1.0
    case = base_case(2.0, objects=[from_behind, obj("parked", 13.25, Y0)])
    assert pdms.score(case, straight(2), "v2")["ttc"] == 0.0


def test_v2_ttc_horizon():
    # an ego accelerating from 5 m/s reaches a cone only after t = 3.1 s (its front at 45.9 m at 4 s; the 0.9 s
    # projection from 3.1 s ends at 45.2 m): v2 evaluates TTC at t = 0..31 only, v1 at 0..40
    accelerating = np.stack([5 * T + 1.5 * T**2, 0 * T, 0 * T], axis=1)
    case = base_case(5.0, objects=[obj("cone", 45.8, Y0, kind="TRAFFIC_CONE", length=0.5, width=0.5)])
    assert pdms.score(case, accelerating, "v2")["ttc"] == 1.0
    assert pdms.score(case, accelerating, "v1")["ttc"] == 0.0


def test_progress_is_clipped_at_zero():
    # the candidate stands still while the reference drives 20 m: raw progress 0, EP 0 (v2: 0 / 20)
    case = base_case(0.0, pdm_reference=straight(5.0))
    assert pdms.score(case, straight(0), "v2")["ep"] == 0.0
    assert pdms.score(case, straight(0), "v1")["ep"] == 0.0


def _jog(x_a: float) -> list:
    # the centreline on the ego's lane centre up to x = x_a, then 0.7 m to the left
    return [[x, Y0, 0.0] for x in range(-60, 12)] + [[x_a, Y0, 0.0]] + [[x, Y0 + 0.7, 0.0] for x in range(12, 251)]


@pytest.mark.parametrize(("x_a", "lk"), [(11.7, 1.0), (11.2, 0.0)])
def test_lk_run_restarts_from_zero(x_a, lk):
    # at 5 m/s the centre passes x_a + 0.5 (more than 0.5 m off from there on) between steps 21 and 22 (x_a = 11.7:
    # 19 steps off to the end) or between 20 and 21 (x_a = 11.2: 20 steps); every step before was within 0.5 m
    case = base_case(5.0, centerline=_jog(x_a))
    assert pdms.score(case, straight(5), "v2")["lk"] == lk


def test_red_light_steps_after_the_horizon():
    # v2 observes 0..40; a case may list red-light steps up to 50 (validate_case), which are not scored
    red = [{"lane_connector_id": "C0", "steps": list(range(51))}]
    assert pdms.score(base_case(x=60, red_lights=red), straight(10), "v2")["tlc"] == 0.0
    late = [{"lane_connector_id": "C0", "steps": [41, 45, 50]}]
    assert pdms.score(base_case(x=60, red_lights=late), straight(10), "v2")["tlc"] == 1.0


def test_the_human_is_scored_without_the_past():
    # the logged past braked at -6 m/s^2: history comfort 0 for any plan; the human, scored alone with no past,
    # has HC 1, so the filter leaves the candidate's HC at 0 (docs/metrics.md §2.7: HC is never filtered)
    past = [[t, 10 * t, Y0, 0.0, 10.0, 0.0, -6.0 if t < 0 else 0.0, 0.0] for t in (-1.5, -1.0, -0.5, 0.0)]
    case = base_case(past_human=past)
    assert pdms.score(case, straight(10), "v2")["hc"] == 0.0
    assert pdms.score(case, straight(10), "v2", human_penalty_filter=True)["hc"] == 0.0
