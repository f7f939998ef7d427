"""navsim_sim's inputs and outputs around the tracker: the initial state row, the refused poses (the bounds are strict;
each message), the trajectory named in simulate_poses' error, and the past human states sampled for history comfort
(navsim: arange(start, end, 0.1 s)[:-1] in integer microseconds). The tracker itself: test_pdms.py and the reference
fixtures."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from autodrive_p3.metrics import navsim_sim as sim

EGO = {"x": 1.0, "y": 2.0, "heading": 0.3, "vx": 4.0, "vy": 0.5, "ax": -1.0, "ay": 0.25, "tire_angle": 0.05}


def test_initial_state():
    # state row: x, y, heading, vx, vy, ax, ay, steering angle, steering rate, yaw rate, yaw acceleration
    assert sim.initial_state(EGO).tolist() == [1.0, 2.0, 0.3, 4.0, 0.5, -1.0, 0.25, 0.05, 0.0, 0.0, 0.0]
    optional = EGO | {"steering_rate": 0.1, "yaw_rate": 0.2, "yaw_acc": -0.3}
    assert sim.initial_state(optional).tolist() == [1.0, 2.0, 0.3, 4.0, 0.5, -1.0, 0.25, 0.05, 0.1, 0.2, -0.3]


def _poses(x=1.0, y=0.0, heading=0.0):
    p = np.array([[2.0 * (k + 1), 0.0, 0.0] for k in range(8)], dtype=object)
    p[3] = [x, y, heading]
    return p.tolist()


# (id, the 4th pose's x, y, heading, the problem or None)
POSE_PROBLEMS = [
    ("plain", 1.0, 0.0, 0.0, None),
    ("NaN x", math.nan, 0.0, 0.0, "non-finite pose"),
    ("inf heading", 1.0, 0.0, math.inf, "non-finite pose"),
    ("null (JSON) y: read as NaN", 1.0, None, 0.0, "non-finite pose"),
    ("x exactly 10 km: accepted (strict bound)", sim.MAX_POSE_M, 0.0, 0.0, None),
    ("y exactly -10 km: accepted", 1.0, -sim.MAX_POSE_M, 0.0, None),
    ("x just over 10 km", sim.MAX_POSE_M * (1 + 1e-15), 0.0, 0.0, "|x|, |y| above 10000 m"),
    ("y just under -10 km", 1.0, -sim.MAX_POSE_M * (1 + 1e-15), 0.0, "|x|, |y| above 10000 m"),
    ("heading exactly 1000 rad: accepted", 1.0, 0.0, sim.MAX_HEADING_RAD, None),
    ("heading just over -1000 rad", 1.0, 0.0, -sim.MAX_HEADING_RAD * (1 + 1e-15), "|heading| above 1000 rad"),
    ("heading 2e4 rad, over both bounds: named as a heading", 1.0, 0.0, 2e4, "|heading| above 1000 rad"),
]


@pytest.mark.parametrize(("name", "x", "y", "heading", "problem"), POSE_PROBLEMS, ids=[c[0] for c in POSE_PROBLEMS])
def test_pose_problem(name, x, y, heading, problem):
    assert sim.pose_problem(_poses(x, y, heading)) == problem


def test_pose_problem_of_no_poses():
    assert sim.pose_problem(np.zeros((0, 3))) is None


def test_simulate_poses_names_the_trajectory():
    init = sim.initial_state(EGO)
    good = np.array(_poses(), dtype=np.float64)
    with pytest.raises(ValueError, match=f"^{re.escape('trajectory 1: |x|, |y| above 10000 m')}$"):
        sim.simulate_poses(init, np.stack([good, np.array(_poses(x=2e4), dtype=np.float64)]))
    with pytest.raises(ValueError, match="^trajectory 0: non-finite pose$"):
        sim.simulate_poses(init, np.stack([np.array(_poses(heading=math.nan), dtype=np.float64), good]))


def test_interpolate_past():
    # every column linear in time from t = -1.5 s to 0 s, each with its own start and slope; the heading crosses
    # +-pi (3.0 -> 3.6 rad, given as 3.6 - 2 pi): unwrapped, interpolated, then wrapped
    start = np.array([-1.5, 0.0, 10.0, 3.0, 1.0, 2.0, 3.0, 4.0])
    end = np.array([0.0, 15.0, -5.0, 3.6 - 2 * math.pi, 4.0, -1.0, 9.0, 0.0])
    mid = (start + end) / 2
    mid[3] = 3.3
    out = sim.interpolate_past(np.stack([start, mid, end]))
    t = np.arange(-15, -1) / 10  # -1.5, -1.4, ..., -0.2 s: 14 samples, the last 0.1 s step dropped
    frac = (t + 1.5) / 1.5
    assert out.shape == (14, 11)
    expected = np.zeros((14, 11))
    for col, i in ((sim.X, 1), (sim.Y, 2), (sim.VX, 4), (sim.VY, 5), (sim.AX, 6), (sim.AY, 7)):
        expected[:, col] = start[i] + frac * (end[i] - start[i])
    expected[:, sim.H] = sim.wrap(3.0 + frac * 0.6)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)
    assert out[-1, sim.H] < 0  # 3.0 + 0.52 rad, past pi: wrapped to -pi + 0.38


def _relative_straight(v: float) -> np.ndarray:
    return np.array([[[v * 0.5 * (k + 1), 0.0, 0.0] for k in range(8)]])


def test_stop_controller_takes_over_at_the_stop_velocity(monkeypatch):
    # at or below STOP_VELOCITY (both the reference speed and the ego's, inclusive) the tracker brakes
    # proportionally, acc = -STOP_GAIN (v - v_ref), instead of the LQR. No fit gives exactly 0.2 m/s, so the bound
    # is moved onto the fitted reference speed (as test_pdms.py's DDC_AT does)
    ego = EGO | {"x": 0.0, "y": 0.0, "heading": 0.0, "vx": 0.0, "vy": 0.0, "ax": 0.0, "ay": 0.0, "tire_angle": 0.0}
    init, rel = sim.initial_state(ego), _relative_straight(0.1)
    velocity, _ = sim._fit_profiles(sim.interpolate_poses(init, sim.relative_to_global(init[:3], rel)))
    v_ref = float(velocity[0, sim.HORIZON])  # the reference speed the first step tracks, about 0.1 m/s
    ka = sim.DT / (sim.DT + sim.ACCEL_TAU)  # the first-order lag on the commanded acceleration
    monkeypatch.setattr(sim, "STOP_VELOCITY", v_ref)  # v_ref == the bound, ego at rest: the stop controller
    acc = sim.simulate_poses(init, rel)[0, 1, sim.AX]
    assert acc == pytest.approx(ka * -sim.STOP_GAIN * (0.0 - v_ref), rel=1e-12)
    # the ego at exactly the bound, the reference at rest: still the stop controller
    monkeypatch.setattr(sim, "STOP_VELOCITY", 0.1)
    init = sim.initial_state(ego | {"vx": 0.1})
    acc = sim.simulate_poses(init, np.zeros((1, 8, 3)))[0, 1, sim.AX]
    assert acc == pytest.approx(ka * -sim.STOP_GAIN * 0.1, rel=1e-12)


def test_simulated_headings_are_wrapped():
    # heading pi - 0.05, turning left: the simulated heading passes pi and is wrapped to [-pi, pi)
    ego = EGO | {"heading": math.pi - 0.05, "vx": 8.0, "vy": 0.0, "ax": 0.0, "ay": 0.0, "tire_angle": 0.0}
    rel = np.array([[[4.0 * (k + 1), 0.1 * (k + 1) ** 2, 0.05 * (k + 1)] for k in range(8)]])
    heading = sim.simulate_poses(sim.initial_state(ego), rel)[0, :, sim.H]
    assert heading.max() < math.pi and heading.min() >= -math.pi
    assert heading[0] > 3.0 and heading[-1] < -2.5  # it went past pi


# (origin x, y, heading; relative pose x, y, heading; global pose written out)
TO_GLOBAL = [
    ((1.0, 2.0, math.pi / 2), (1.0, 0.5, 0.1), (0.5, 3.0, math.pi / 2 + 0.1)),  # forward is +y, left is -x
    ((0.0, 0.0, math.pi), (2.0, 1.0, 0.0), (-2.0, -1.0, -math.pi)),  # facing -x; heading pi wraps to -pi
    ((5.0, -1.0, -math.pi / 2), (3.0, -2.0, 3.0), (3.0, -4.0, 3.0 - math.pi / 2)),
]


@pytest.mark.parametrize(("origin", "pose", "expected"), TO_GLOBAL)
def test_relative_to_global(origin, pose, expected):
    got = sim.relative_to_global(np.array(origin), np.array([pose]))[0]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
