"""NAVSIM's ego simulation, re-implemented in batch numpy: poses -> 41 states -> LQR tracker + kinematic bicycle.

Follows docs/metrics.md §2.2 (navsim ``pdm_score.transform_trajectory``, ``PDMSimulator``,
``BatchLQRTracker``, ``BatchKinematicBicycleModel``), with the reference constants. State rows use navsim's
``StateIndex`` layout, all at the rear axle, global frame::

    [x, y, heading, vx, vy, ax, ay, steering_angle, steering_rate, yaw_rate, yaw_acc]

Differences from the reference are numerical only: the LQR's 10-step lateral dynamics product is computed in
closed form (the matrices are upper unitriangular), every proposal of a batch is stepped together, and the
regularised least-squares fits use ``np.linalg.solve`` on the (positive definite) normal equations.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

# nuPlan get_pacifica_parameters()
WHEEL_BASE = 3.089
REAR_AXLE_TO_CENTER = 1.461
HALF_LENGTH = 5.176 / 2.0
HALF_WIDTH = 1.1485
LENGTH = 5.176
WIDTH = 2.297

DT = 0.1  # simulation step [s]
NUM_STEPS = 40  # 4 s horizon -> 41 states
POSE_DT = 0.5  # candidate pose spacing [s]

# BatchLQRTracker defaults
Q_LON, R_LON = 10.0, 1.0
Q_LAT = (1.0, 10.0, 0.0)  # lateral error, heading error, steering angle
R_LAT = 1.0
HORIZON = 10
JERK_PENALTY = 1e-4
CURVATURE_RATE_PENALTY = 1e-2
INITIAL_CURVATURE_PENALTY = 1e-10
STOP_GAIN = 0.5
STOP_VELOCITY = 0.2

# BatchKinematicBicycleModel defaults
MAX_STEER = np.pi / 3
ACCEL_TAU = 0.2
STEER_TAU = 0.05

X, Y, H, VX, VY, AX, AY, STEER, STEER_RATE, YAW_RATE, YAW_ACC = range(11)


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angle to [-pi, pi) (nuPlan principal_value)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _normalize(angle: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(angle), np.cos(angle))


def initial_state(ego: dict) -> np.ndarray:
    """(11,) state row of a case's ``ego`` record."""
    s = np.zeros(11)
    s[[X, Y, H, VX, VY, AX, AY, STEER]] = [ego[k] for k in ("x", "y", "heading", "vx", "vy", "ax", "ay", "tire_angle")]
    s[STEER_RATE] = ego.get("steering_rate", 0.0)
    s[YAW_RATE] = ego.get("yaw_rate", 0.0)
    s[YAW_ACC] = ego.get("yaw_acc", 0.0)
    return s


def relative_to_global(origin: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(..., 3) poses relative to ``origin`` (x, y, heading) -> global poses (heading wrapped).

    >>> relative_to_global(np.array([1.0, 2.0, np.pi / 2]), np.array([[1.0, 0.0, 0.0]])).round(6).tolist()
    [[1.0, 3.0, 1.570796]]
    """
    c, s = np.cos(origin[2]), np.sin(origin[2])
    x = origin[0] + c * poses[..., 0] - s * poses[..., 1]
    y = origin[1] + s * poses[..., 0] + c * poses[..., 1]
    return np.stack([x, y, wrap(origin[2] + poses[..., 2])], axis=-1)


def interpolate_poses(init: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Reference states: the initial pose + (B, 8, 3) global poses at 0.5 s -> (B, 41, 3) poses at 0.1 s.

    Linear in x, y; heading unwrapped along the keyframes, interpolated linearly, wrapped (nuPlan
    ``InterpolatedTrajectory``). Only the poses matter: the tracker ignores the keyframes' velocities.
    """
    b = poses.shape[0]
    keys = np.concatenate([np.broadcast_to(init[:3], (b, 1, 3)), poses], axis=1)  # (B, 9, 3)
    heading = np.unwrap(keys[..., 2], axis=1)
    # 41 samples at 0.1 s = each 0.5 s segment split into 5, plus the end point
    seg = np.repeat(np.arange(8), 5)
    frac = np.tile(np.arange(5) / 5.0, 8)
    out = np.empty((b, NUM_STEPS + 1, 3))
    for i, col in enumerate((keys[..., 0], keys[..., 1], heading)):
        out[:, :-1, i] = col[:, seg] + frac * (col[:, seg + 1] - col[:, seg])
        out[:, -1, i] = col[:, -1]
    out[..., 2] = wrap(out[..., 2])
    return out


def _cumsum0(x: np.ndarray) -> np.ndarray:
    """Cumulative sum along axis 1 with a leading 0 (integrates derivatives from an initial condition)."""
    out = np.zeros((x.shape[0], x.shape[1] + 1))
    np.cumsum(x, axis=1, out=out[:, 1:])
    return out


def jerk_regulariser(m: int) -> np.ndarray:
    """The (m - 2, m) "jerk" matrix of navsim's velocity fit over the unknowns [v0, a_1..a_{m-1}], AS navsim builds it.

    navsim's ``_make_banded_difference_matrix`` writes the +1 band first and then the -1 band over the columns it
    shares with it, so every row but the last is -a_j alone (a ridge penalty on the accelerations) and only the last
    row is a difference a_{m-1} - a_{m-2}. nuPlan's own tracker builds the true banded matrix; NAVSIM scores with the
    batch one, and so do we (measured: up to 0.9 m/s of fitted speed and 0.2 m of simulated position otherwise).

    >>> jerk_regulariser(5)[:, 1:].tolist()
    [[-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 1.0]]
    """
    r = np.zeros((m - 2, m))
    r[:, 1:-1] -= np.eye(m - 2)
    r[-1, -1] = 1.0
    return r


@lru_cache(maxsize=8)
def _jerk_gram(m: int) -> np.ndarray:
    r = jerk_regulariser(m)
    return r.T @ r


def _fit_profiles(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and curvature profiles (B, 40) fitted to (B, 41, 3) poses by regularised least squares."""
    b, n, _ = poses.shape
    m = n - 1  # displacements
    dxy = np.diff(poses[..., :2], axis=1)  # (B, m, 2)
    dh = _normalize(np.diff(poses[..., 2], axis=1))  # (B, m)
    cos, sin = np.cos(poses[:, :-1, 2]), np.sin(poses[:, :-1, 2])

    # 1. displacement_i = dt * (v0 + dt * sum_{1<=j<=i} a_j) * (cos h_i, sin h_i); unknowns [v0, a_1..a_{m-1}]
    direction = np.stack([cos, sin], axis=-1).reshape(b, 2 * m)  # rows: dx_0, dy_0, dx_1, ...
    lower = np.tril(np.ones((m, m)))
    lower[:, 0] = 1.0 / DT
    a_mat = direction[..., None] * np.repeat(lower, 2, axis=0)[None] * DT**2  # (B, 2m, m)
    normal = np.einsum("bki,bkj->bij", a_mat, a_mat) + JERK_PENALTY * _jerk_gram(m)
    rhs = np.einsum("bki,bk->bi", a_mat, dxy.reshape(b, 2 * m))
    sol = np.linalg.solve(normal, rhs[..., None])[..., 0]
    velocity = sol[:, :1] + _cumsum0(sol[:, 1:] * DT)  # (B, m)

    # 2. dh_i = dt * v_i * (k0 + dt * sum_{1<=j<=i} kr_j); unknowns [k0, kr_1..kr_{m-1}]
    c_mat = np.tril(np.ones((m, m)))[None] * (velocity[..., None] * DT**2)
    c_mat[:, :, 0] = velocity * DT
    reg = CURVATURE_RATE_PENALTY * np.eye(m)
    reg[0, 0] = INITIAL_CURVATURE_PENALTY
    normal = np.einsum("bki,bkj->bij", c_mat, c_mat) + reg
    rhs = np.einsum("bki,bk->bi", c_mat, dh)
    sol = np.linalg.solve(normal, rhs[..., None])[..., 0]
    curvature = sol[:, :1] + _cumsum0(sol[:, 1:] * DT)
    return velocity, curvature


# The lateral LQR propagates the error state through the 10 horizon steps with M_k = I + a_k E01 + b_k E12
# (a_k = v_k dt, b_k = v_k dt / L) and the affine term h_k = -v_k kappa_k dt, v_k = v0 + c k (c = accel dt). All
# products of these upper unitriangular matrices are polynomials in (v0, c) with constant coefficients over k:
_K = np.arange(HORIZON, dtype=np.float64)
_P = _K * (_K - 1) / 2  # sum_{j<k} j
_T = _K.sum() - _K * (_K + 1) / 2  # sum_{j>k} j
_N = float(HORIZON)
_SK, _SKK = _K.sum(), (_K**2).sum()
_CORNER = (_SK, (_P + _K**2).sum(), (_K * _P).sum())  # sum_k v_k sum_{j<k} v_j
_I, _J = np.triu_indices(HORIZON, 1)  # i < j
_B0 = (_I.sum(), (_I * (_I + _J)).sum(), (_I * _I * _J).sum())  # sum_{i<j} i v_i v_j
# weights of the kappa sums: S1 = sum kappa_k, S2 = sum k kappa_k, and the three terms of g0
KAPPA_WEIGHTS = np.stack([np.ones(HORIZON), _K, (HORIZON - 1) - _K, _T + _K * ((HORIZON - 1) - _K), _K * _T])


def lateral_command(lat_err, head_err, steer, v0, c, s1, s2, s3, s4, s5) -> float:
    """One-step lateral LQR steering rate for one proposal (floats), closed form of navsim's 10-step product."""
    dt, lb = DT, WHEEL_BASE
    tot_a = dt * (_N * v0 + _SK * c)
    corner = dt * dt / lb * (v0 * v0 * _CORNER[0] + v0 * c * _CORNER[1] + c * c * _CORNER[2])
    b0 = dt**3 / lb * (v0 * v0 * _B0[0] + v0 * c * _B0[1] + c * c * _B0[2])
    b1 = dt * dt / lb * (_SK * v0 + _SKK * c)
    g0 = -dt * dt * (v0 * v0 * s3 + v0 * c * s4 + c * c * s5)
    g1 = -dt * (v0 * s1 + c * s2)
    e0 = lat_err + tot_a * head_err + corner * steer + g0
    e1 = math.atan2(math.sin(head_err + tot_a / lb * steer + g1), math.cos(head_err + tot_a / lb * steer + g1))
    # Q = diag(1, 10, 0), R = 1: the steering-angle error has no weight
    q0, q1 = Q_LAT[0], Q_LAT[1]
    return -(q0 * b0 * e0 + q1 * b1 * e1) / (q0 * b0 * b0 + q1 * b1 * b1 + R_LAT)


def simulate(init: np.ndarray, ref_poses: np.ndarray) -> np.ndarray:
    """Track (B, 41, 3) reference poses from the initial state (11,): (B, 41, 11) simulated states.

    The 40 sequential steps run on Python floats per proposal (far cheaper than numpy calls on tiny arrays); the
    profile fits and the tracker's look-ahead sums are batched numpy.
    """
    b = ref_poses.shape[0]
    velocity, curvature = _fit_profiles(ref_poses)
    n_prof = velocity.shape[1]
    idx = np.arange(NUM_STEPS)
    ref_idx = np.minimum(idx + HORIZON, n_prof - 1)
    window = np.minimum(idx[:, None] + _K.astype(int)[None], ref_idx[:, None])  # (40, 10)
    kappa_sums = np.einsum("bik,wk->biw", curvature[:, window], KAPPA_WEIGHTS).tolist()  # (B, 40, 5)
    v_refs = velocity[:, ref_idx].tolist()
    refs = ref_poses.tolist()
    out = np.empty((b, NUM_STEPS + 1, 11))
    out[:, 0] = init
    gain = HORIZON * DT  # v_N = v_0 + (N dt) a: the one-step longitudinal LQR
    lon = gain * Q_LON / (gain * Q_LON * gain + R_LON)
    ka, ks = DT / (DT + ACCEL_TAU), DT / (DT + STEER_TAU)
    cos, sin, tan, atan2 = math.cos, math.sin, math.tan, math.atan2
    for p in range(b):
        x, y, h, v, _, a, _, st, _, w, _ = init.tolist()
        rows = []
        for i in range(NUM_STEPS):
            rx, ry, rh = refs[p][i]
            v_ref = v_refs[p][i]
            if v_ref <= STOP_VELOCITY and v <= STOP_VELOCITY:
                acc_cmd, rate_cmd = -STOP_GAIN * (v - v_ref), 0.0
            else:
                acc_cmd = -lon * (v - v_ref)
                ex, ey = x - rx, y - ry
                lat_err = -ex * sin(rh) + ey * cos(rh)
                head_err = atan2(sin(h - rh), cos(h - rh))
                rate_cmd = lateral_command(lat_err, head_err, st, v, acc_cmd * DT, *kappa_sums[p][i])
            # bicycle: first-order lag on acceleration and steering, explicit Euler from the old state
            acc = ka * (acc_cmd - a) + a
            new_st = ks * ((DT * rate_cmd + st) - st) + st
            rate = (new_st - st) / DT
            nx, ny = x + v * cos(h) * DT, y + v * sin(h) * DT
            nh = (h + v * tan(st) / WHEEL_BASE * DT + math.pi) % (2 * math.pi) - math.pi
            nv = v + acc * DT
            nst = min(max(st + rate * DT, -MAX_STEER), MAX_STEER)
            nw = nv * tan(nst) / WHEEL_BASE
            rows.append((nx, ny, nh, nv, 0.0, acc, 0.0, nst, rate, nw, (nw - w) / DT))
            x, y, h, v, a, st, w = nx, ny, nh, nv, acc, nst, nw
        out[p, 1:] = rows
    return out


# A candidate pose beyond 10 km of the ego (or a heading beyond 1000 rad) is no plan for a 4 s horizon; such
# values overflow the LQR fit (1e20 m raised LinAlgError) and the polygon tests (GEOSException).
MAX_POSE_M = 1e4
MAX_HEADING_RAD = 1e3


def pose_problem(rel_poses: np.ndarray) -> str | None:
    """Why one (8, 3) relative trajectory cannot be simulated (non-finite or absurd values), or None.

    >>> pose_problem(np.array([[1e20, 0.0, 0.0]] * 8))
    '|x|, |y| above 10000 m'
    """
    p = np.asarray(rel_poses, dtype=np.float64)
    if not np.isfinite(p).all():
        return "non-finite pose"
    if np.abs(p[..., :2]).max(initial=0.0) > MAX_POSE_M:
        return f"|x|, |y| above {MAX_POSE_M:g} m"
    if np.abs(p[..., 2]).max(initial=0.0) > MAX_HEADING_RAD:
        return f"|heading| above {MAX_HEADING_RAD:g} rad"
    return None


def simulate_poses(init: np.ndarray, rel_poses: np.ndarray) -> np.ndarray:
    """(B, 8, 3) relative candidate poses -> (B, 41, 11) simulated states (the full NAVSIM ego pipeline).

    A non-finite or absurd trajectory (:func:`pose_problem`) is refused with a ValueError naming its index.
    """
    for i, p in enumerate(np.asarray(rel_poses, dtype=np.float64)):
        why = pose_problem(p)
        if why:
            raise ValueError(f"trajectory {i}: {why}")
    global_poses = relative_to_global(init[:3], np.asarray(rel_poses, dtype=np.float64))
    return simulate(init, interpolate_poses(init, global_poses))


def interpolate_past(past: np.ndarray) -> np.ndarray:
    """Past human states (N, 8) [t, x, y, heading, vx, vy, ax, ay] -> (K, 11) state rows for history comfort.

    Sampled like navsim: times ``arange(start, end, 0.1)[:-1]`` in integer microseconds; linear in x, y,
    velocities and accelerations, unwrapped heading; steering, yaw rate and yaw acceleration 0.
    """
    t_us = np.round(past[:, 0] * 1e6).astype(np.int64)
    times = np.arange(t_us[0], t_us[-1], 100_000, dtype=np.int64)[:-1]
    out = np.zeros((len(times), 11))
    for col, src in ((X, 1), (Y, 2), (VX, 4), (VY, 5), (AX, 6), (AY, 7)):
        out[:, col] = np.interp(times, t_us, past[:, src])
    out[:, H] = wrap(np.interp(times, t_us, np.unwrap(past[:, 3])))
    return out
