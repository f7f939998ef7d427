"""NAVSIM comfort bounds at their boundaries: every nuPlan v1 bound (strict) just inside, at and just outside, and
the v2 extended-comfort RMS limits (inclusive). Signals are chosen so the Savitzky-Golay filters reproduce them
exactly (constants, lines, parabolas: degree <= the filter's), after the scorer's rounding to 8 decimals; then the
filters' windows and orders on a wave no filter reproduces, the history-comfort centre shift, the EC frame gap."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import savgol_filter

from autodrive_p3.metrics import navsim_comfort as nc
from autodrive_p3.metrics import navsim_sim as sim
from autodrive_p3.metrics.navsim_comfort import comfort_checks_v1, extended_comfort

_t = np.arange(41) * 0.1
CHECKS = ("lon_accel", "lat_accel", "jerk", "lon_jerk", "yaw_accel", "yaw_rate")  # comfort_checks_v1 columns


def _states(**cols) -> np.ndarray:
    s = np.zeros((1, 41, 11))
    for k, v in cols.items():
        s[0, :, {"ax": sim.AX, "ay": sim.AY, "h": sim.H}[k]] = v
    return s


def _ramp(peak: float) -> np.ndarray:
    """A rising acceleration whose filtered jerk peaks at ``peak``. The jerk filters (window 8, then 41) do not
    reproduce a line exactly (the even window shifts the fit half a step, and 'interp' refits the edges), so the
    unit ramp's filtered peak is measured and scaled; the exact-bound case is checked on the comparison below."""
    unit = np.abs(nc._sg(nc._sg(_t[None], 8, 2), 41, 2, deriv=1)).max()
    return _t * peak / unit


# (check, states, passes): the check's column only (a signal built for one bound may break another)
BOUNDS_V1 = [
    ("lon_accel", _states(ax=2.39), True),  # 2.39 m/s^2: just under the 2.40 maximum
    ("lon_accel", _states(ax=2.40), False),  # at 2.40: the bound is strict
    ("lon_accel", _states(ax=2.41), False),  # above
    ("lon_accel", _states(ax=2.40 - 4e-9), False),  # rounded to 8 decimals first: on the bound
    ("lon_accel", _states(ax=-4.04), True),  # braking -4.04: just inside the -4.05 minimum
    ("lon_accel", _states(ax=-4.05), False),  # at -4.05: strict
    ("lon_accel", _states(ax=-4.06), False),  # beyond
    ("lat_accel", _states(ay=4.88), True),  # |lat| 4.88: just under 4.89
    ("lat_accel", _states(ay=4.89), False),  # at 4.89: strict
    ("lat_accel", _states(ay=-4.90), False),  # beyond, the other side
    ("jerk", _states(ay=_ramp(8.36)), True),  # peak |jerk| 8.36 m/s^3: just under 8.37
    ("jerk", _states(ay=_ramp(8.38)), False),  # peak 8.38: above
    ("lon_jerk", _states(ax=_ramp(4.12)), True),  # peak lon jerk 4.12: just under 4.13
    ("lon_jerk", _states(ax=-_ramp(4.14)), False),  # peak -4.14: beyond, negative
    ("yaw_accel", _states(h=0.5 * 1.92 * _t**2), True),  # yaw accel 1.92 rad/s^2: just under 1.93
    ("yaw_accel", _states(h=0.5 * 1.93 * _t**2), False),  # at 1.93: strict
    ("yaw_accel", _states(h=0.5 * 1.94 * _t**2), False),  # above
    ("yaw_rate", _states(h=0.94 * _t), True),  # yaw rate 0.94 rad/s: just under 0.95
    ("yaw_rate", _states(h=0.95 * _t), False),  # at 0.95: strict
    ("yaw_rate", _states(h=-0.96 * _t), False),  # beyond, turning right
]


@pytest.mark.parametrize(
    ("check", "states", "passes"), BOUNDS_V1, ids=[f"{c[0]}-{i}" for i, c in enumerate(BOUNDS_V1)]
)
def test_v1_bound(check, states, passes):
    assert bool(comfort_checks_v1(states)[0, CHECKS.index(check)]) is passes


# The filtered jerk exactly at its bound, as the comparison sees it (no signal filters to exactly 8.37 or 4.13).
JERK_AT = [
    ("jerk", nc.MAX_ABS_MAG_JERK, False),  # |jerk| = 8.37: strict, fails
    ("jerk", -nc.MAX_ABS_MAG_JERK, False),  # -8.37: fails
    ("lon_jerk", nc.MAX_ABS_LON_JERK, False),  # lon jerk = 4.13: strict, fails
    ("lon_jerk", -nc.MAX_ABS_LON_JERK, False),  # -4.13: fails
]


@pytest.mark.parametrize(("check", "value", "passes"), JERK_AT)
def test_jerk_at_bound(check, value, passes):
    bound = nc.MAX_ABS_MAG_JERK if check == "jerk" else nc.MAX_ABS_LON_JERK
    assert bool(nc._within(np.full((1, 41), value), -bound, bound)[0]) is passes


def _ec_pair(feature: str, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """(current, previous) (41, 11) whose overlap differs by a constant ``delta`` in one EC feature only."""
    cur, prev = np.zeros((41, 11)), np.zeros((41, 11))
    if feature == "acceleration":  # |a| differs by delta: RMS delta (jerk 0 in both)
        cur[:, sim.AX] = 1.0 + delta
        prev[:, sim.AX] = 1.0
    else:  # yaw rate differs by delta (yaw accel 0 in both)
        cur[:, sim.H] = delta * _t
    return cur, prev


# (feature, RMS difference, EC): the limits are inclusive (RMS <= limit passes)
EC_BOUNDS = [
    ("acceleration", 0.69, 1.0),  # |a| RMS difference 0.69: under the 0.7 limit
    ("acceleration", 0.70, 1.0),  # at 0.7: still comfortable (<=)
    ("acceleration", 0.71, 0.0),  # above
    ("yaw_rate", 0.09, 1.0),  # yaw-rate RMS difference 0.09: under the 0.1 limit
    ("yaw_rate", 0.10, 1.0),  # at 0.1: still comfortable (<=)
    ("yaw_rate", 0.11, 0.0),  # above
]


@pytest.mark.parametrize(("feature", "delta", "ec"), EC_BOUNDS)
def test_extended_comfort_bound(feature, delta, ec):
    assert extended_comfort(*_ec_pair(feature, delta)) == ec


# The filters' windows and orders, pinned on a signal no filter reproduces exactly (the cases above are polynomials
# of degree <= the filter's, which any window or order passes through unchanged): scipy's savgol_filter with
# nuPlan's parameters, rounded to 8 decimals, written out independently of the scorer's matrix form.
def _ref(y, window, poly, deriv=0):
    return np.round(savgol_filter(y, min(window, y.shape[-1]), poly, deriv=deriv, delta=0.1, axis=-1), 8)


_wave = 1.0 + 0.3 * np.sin(2.1 * _t + 0.4) + 0.2 * np.sin(5.3 * _t + 1.0) + 0.05 * np.sin(11.0 * _t)  # > 0

# (check, column, v1 filtered signal of the wave): jerk on |a| = ay here (positive), lon jerk on ax
FILTERS_V1 = [
    ("jerk", "ay", _ref(_ref(_wave, 8, 2), 41, 2, deriv=1), nc.MAX_ABS_MAG_JERK),
    ("lon_jerk", "ax", _ref(_ref(_wave, 8, 2), 41, 2, deriv=1), nc.MAX_ABS_LON_JERK),
    ("yaw_accel", "h", _ref(_wave, 5, 3, deriv=2), nc.MAX_ABS_YAW_ACCEL),
    ("yaw_rate", "h", _ref(_wave, 5, 2, deriv=1), nc.MAX_ABS_YAW_RATE),
]


@pytest.mark.parametrize(("check", "column", "filtered", "bound"), FILTERS_V1, ids=[f[0] for f in FILTERS_V1])
def test_v1_filters_on_a_wave(check, column, filtered, bound):
    # the wave scaled so that its filtered peak sits 1e-6 (relative) under, then over the bound
    scale = bound / np.abs(filtered).max()
    for factor, passes in ((1 - 1e-6, True), (1 + 1e-6, False)):
        states = _states(**{column: _wave * scale * factor})
        assert bool(comfort_checks_v1(states)[0, CHECKS.index(check)]) is passes, factor


def test_ec_features_on_a_wave():
    # the four EC signals: |a| (window 8, order 2), its jerk (15, 2, first derivative), the yaw rate and the yaw
    # acceleration (window 5, order 2, first and second derivatives)
    s = np.zeros((1, 41, 11))
    s[0, :, sim.AX], s[0, :, sim.AY], s[0, :, sim.H] = _wave, 0.5 * _wave[::-1], 0.3 * _wave
    acc = _ref(np.hypot(_wave, 0.5 * _wave[::-1]), 8, 2)
    expected = {
        "acceleration": acc,
        "jerk": _ref(acc, 15, 2, deriv=1),
        "yaw_rate": _ref(0.3 * _wave, 5, 2, deriv=1),
        "yaw_accel": _ref(0.3 * _wave, 5, 2, deriv=2),
    }
    got = nc._ec_features(s)
    assert list(got) == list(expected)
    for name, value in expected.items():
        assert np.allclose(got[name][0], value, rtol=0, atol=2e-8), name


# History comfort moves the longitudinal acceleration to the vehicle centre: a + d w^2 + d dw (d = 1.461 m), with
# w and dw the yaw-rate and yaw-acceleration columns (the heading, and so the yaw checks, stay 0)
HC_CENTRE = [
    ({"w": 1.25}, 1.0),  # + d w^2 = 2.283 m/s^2: under the 2.40 maximum (d w^3 would be 2.853)
    ({"w": 1.4}, 0.0),  # + d w^2 = 2.864: over (subtracted, it would pass)
    ({"dw": 1.8}, 0.0),  # + d dw = 2.630: over (subtracted, it would pass)
    ({"dw": -1.8}, 1.0),  # - 2.630: inside the -4.05 minimum
]


@pytest.mark.parametrize(("columns", "hc"), HC_CENTRE)
def test_history_comfort_centre_shift(columns, hc):
    s = np.zeros((1, 41, 11))
    for name, value in columns.items():
        s[0, :, {"w": sim.YAW_RATE, "dw": sim.YAW_ACC}[name]] = value
    assert nc.history_comfort(s[0, :4], s).tolist() == [hc]


# History comfort's windows (8 for the accelerations, 15 for the jerks) on 4 past + 41 simulated states, treated as
# one uniform 0.1 s series: a slow wave straddling the lon-accel bound, a fast one straddling the lon-jerk bound
_t45 = np.arange(45) * 0.1
HC_WAVES = [
    ("lon_accel", 1.0 + 0.2 * np.sin(1.3 * _t45) + 0.1 * np.sin(3.1 * _t45 + 0.5), nc.MAX_LON_ACCEL),
    ("lon_jerk", np.sin(6.0 * _t45) + 0.3 * np.sin(2.3 * _t45 + 1.0), nc.MAX_ABS_LON_JERK),
]


@pytest.mark.parametrize(("check", "wave", "bound"), HC_WAVES, ids=[w[0] for w in HC_WAVES])
def test_history_comfort_windows_on_a_wave(check, wave, bound):
    filtered = _ref(wave, 8, 2) if check == "lon_accel" else _ref(_ref(wave, 8, 2), 15, 2, deriv=1)
    scale = bound / np.abs(filtered).max()
    for factor, hc in ((1 - 1e-6, 1.0), (1 + 1e-6, 0.0)):
        s = np.zeros((1, 45, 11))
        s[0, :, sim.AX] = wave * scale * factor
        assert nc.history_comfort(s[0, :4], s[:, 4:]).tolist() == [hc], factor


@pytest.mark.parametrize("interval_s", [0.0, 0.55, -0.1])
def test_extended_comfort_interval_bounds(interval_s):
    # the frame gap is open on both sides: 0 s (the same frame) and 0.55 s are refused
    s = np.zeros((41, 11))
    with pytest.raises(ValueError, match=r"^extended_comfort: frames must be 0 < dt < 0\.55 s apart"):
        extended_comfort(s, s, interval_s)


def test_unwrap_brings_each_step_into_pi_per_row():
    # nuPlan's unwrap: every step's heading change is brought into [-pi, pi] by whole turns, row by row (a second
    # trajectory in the batch is not shifted by the first one's turns)
    steps = np.array([1.2, -1.2, 0.9, 2.05, -2.9]) * np.pi  # -> -0.8, 0.8, 0.9, 0.05, -0.9 (pi)
    h = np.stack([np.concatenate([[0.3], 0.3 + np.cumsum(steps)]), np.full(6, 0.3)])
    u = nc._unwrap(h)
    assert np.allclose(np.diff(u[0]) / np.pi, [-0.8, 0.8, 0.9, 0.05, -0.9])
    assert u[0, 0] == 0.3 and np.array_equal(u[1], h[1])
    # a heading wrapped at +-pi scores as the continuous turn it is
    turn = 0.9 * _t + np.pi - 1.0  # passes +pi at t = 1.1 s
    wrapped = (turn + np.pi) % (2 * np.pi) - np.pi
    assert np.array_equal(comfort_checks_v1(_states(h=wrapped)), comfort_checks_v1(_states(h=turn)))
