"""NAVSIM comfort metrics on simulated ego states: v1.1 comfort, v2 history comfort (HC), v2 extended comfort (EC).

Re-implemented from docs/metrics.md §2.5 (navsim ``pdm_comfort_metrics.py`` on v1.1 and main).
States are (B, T, 11) rows in ``navsim_sim`` layout at 0.1 s. Every signal is a Savitzky-Golay filter
(``scipy.signal.savgol_filter``, mode 'interp') rounded to 8 decimals; bounds are strict.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.signal import savgol_filter

from autodrive_p3.metrics.navsim_sim import AX, AY, DT, REAR_AXLE_TO_CENTER, YAW_ACC, YAW_RATE, H

# nuPlan comfort bounds
MAX_ABS_MAG_JERK = 8.37  # [m/s^3]
MAX_ABS_LAT_ACCEL = 4.89  # [m/s^2]
MAX_LON_ACCEL, MIN_LON_ACCEL = 2.40, -4.05  # [m/s^2]
MAX_ABS_YAW_ACCEL = 1.93  # [rad/s^2]
MAX_ABS_LON_JERK = 4.13  # [m/s^3]
MAX_ABS_YAW_RATE = 0.95  # [rad/s]
# v2 extended comfort: RMS of the frame-to-frame difference
EC_THRESHOLDS = {"acceleration": 0.7, "jerk": 0.5, "yaw_rate": 0.1, "yaw_accel": 0.1}


@lru_cache(maxsize=64)
def _sg_matrix(n: int, window: int, poly: int, deriv: int) -> np.ndarray:
    """savgol_filter (mode 'interp') is linear in its input: its (n, n) matrix, applied as y @ M."""
    delta = float(np.diff(np.arange(n) * DT).mean())  # nuPlan: mean spacing of the time stamps
    return savgol_filter(np.eye(n), min(window, n), poly, deriv=deriv, delta=delta, axis=0).T


def _sg(y: np.ndarray, window: int, poly: int, deriv: int = 0) -> np.ndarray:
    return np.round(y @ _sg_matrix(y.shape[-1], window, poly, deriv), 8)


def _unwrap(h: np.ndarray) -> np.ndarray:
    """nuPlan's phase unwrap: successive differences brought into [-pi, pi] by rounding to 2 pi multiples."""
    adj = np.zeros_like(h)
    adj[..., 1:] = np.cumsum(np.round(np.diff(h, axis=-1) / (2 * np.pi)), axis=-1)
    return h - 2 * np.pi * adj


def _within(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return ((x > lo) & (x < hi)).all(axis=-1)


def _checks(lon_acc, lat_acc, mag_acc_src, lon_jerk_src, heading, acc_window, jerk_window) -> np.ndarray:
    """The six nuPlan comfort checks (B, 6) given the raw signals (B, T)."""
    yaw = _unwrap(heading)
    lon = _sg(lon_acc, acc_window, 2)
    lat = _sg(lat_acc, acc_window, 2)
    jerk = _sg(_sg(mag_acc_src, 8, 2), jerk_window, 2, deriv=1)
    lon_jerk = _sg(_sg(lon_jerk_src, 8, 2), jerk_window, 2, deriv=1)
    yaw_acc = _sg(yaw, 5, 3, deriv=2)
    yaw_rate = _sg(yaw, 5, 2, deriv=1)
    return np.stack(
        [
            _within(lon, MIN_LON_ACCEL, MAX_LON_ACCEL),
            _within(lat, -MAX_ABS_LAT_ACCEL, MAX_ABS_LAT_ACCEL),
            _within(jerk, -MAX_ABS_MAG_JERK, MAX_ABS_MAG_JERK),
            _within(lon_jerk, -MAX_ABS_LON_JERK, MAX_ABS_LON_JERK),
            _within(yaw_acc, -MAX_ABS_YAW_ACCEL, MAX_ABS_YAW_ACCEL),
            _within(yaw_rate, -MAX_ABS_YAW_RATE, MAX_ABS_YAW_RATE),
        ],
        axis=-1,
    )


def comfort_v1(states: np.ndarray) -> np.ndarray:
    """v1.1 comfort (B,) in {0, 1}: rear-axle accelerations, acceleration/jerk windows = the whole horizon (41).

    >>> s = np.zeros((1, 41, 11)); comfort_v1(s).tolist()
    [1.0]
    """
    n = states.shape[1]
    ax, ay = states[..., AX], states[..., AY]
    checks = _checks(ax, ay, np.hypot(ax, ay), ax, states[..., H], acc_window=n, jerk_window=n)
    return checks.all(axis=-1).astype(np.float64)


def comfort_checks_v1(states: np.ndarray) -> np.ndarray:
    """The six v1.1 checks (B, 6): lon accel, lat accel, jerk, lon jerk, yaw accel, yaw rate (for diagnostics)."""
    n = states.shape[1]
    ax, ay = states[..., AX], states[..., AY]
    return _checks(ax, ay, np.hypot(ax, ay), ax, states[..., H], acc_window=n, jerk_window=n)


def history_comfort(past: np.ndarray, states: np.ndarray) -> np.ndarray:
    """v2 history comfort (B,): past human states (K, 11) + simulated (B, 41, 11), treated as uniform 0.1 s.

    Longitudinal signals are shifted to the vehicle centre (a + d w^2 + d dw, d = 1.461); windows 8 and 15.
    """
    b = states.shape[0]
    padded = np.concatenate([np.broadcast_to(past, (b, *past.shape)), states], axis=1)
    ax, ay = padded[..., AX], padded[..., AY]
    w, dw = padded[..., YAW_RATE], padded[..., YAW_ACC]
    ax_c = ax + REAR_AXLE_TO_CENTER * w**2 + REAR_AXLE_TO_CENTER * dw
    checks = _checks(ax_c, ay, np.hypot(ax, ay), ax_c, padded[..., H], acc_window=8, jerk_window=15)
    return checks.all(axis=-1).astype(np.float64)


def _ec_features(states: np.ndarray) -> dict[str, np.ndarray]:
    yaw = _unwrap(states[..., H])
    acc = _sg(np.hypot(states[..., AX], states[..., AY]), 8, 2)
    return {
        "acceleration": acc,
        "jerk": _sg(acc, 15, 2, deriv=1),
        "yaw_rate": _sg(yaw, 5, 2, deriv=1),
        "yaw_accel": _sg(yaw, 5, 2, deriv=2),
    }


def extended_comfort(current: np.ndarray, previous: np.ndarray, interval_s: float = 0.5) -> float:
    """v2 two-frame extended comfort (1.0 or 0.0) of one token's simulated states (41, 11) against the previous
    frame's (41, 11) of the same log, ``interval_s`` (0 < . < 0.55 s) earlier; both in the global frame.

    >>> s = np.zeros((41, 11)); extended_comfort(s, s)
    1.0
    """
    if not 0 < interval_s < 0.55:
        raise ValueError(f"extended_comfort: frames must be 0 < dt < 0.55 s apart, got {interval_s}")
    k = round(interval_s / DT)
    f_cur, f_prev = _ec_features(current[None, :-k]), _ec_features(previous[None, k:])
    ok = all(np.sqrt(np.mean((f_cur[n] - f_prev[n]) ** 2)) <= EC_THRESHOLDS[n] for n in EC_THRESHOLDS)
    return float(ok)
