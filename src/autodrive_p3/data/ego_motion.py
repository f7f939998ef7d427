"""Synthetic ego-motion samples: text-only practice at reading speed and history and writing the future.

The embedded stand-in for what a pretrained Qwen2.5-VL brings to cold-start SFT: it already reads numbers and
continues a motion. A randomly initialised 1M-parameter model has to learn that extrapolation from the world's
~2k train samples, which it memorises before it generalises (docs/demo.md). Here an unlimited supply of
kinematically consistent motions, rendered in the benchmarks' own prompt and answer format (answer frame: x right,
y forward, metres; NAVSIM headings counter-clockwise, radians), teaches the arithmetic; the world's samples
still teach what the cameras show.

A motion is simulated at 20 Hz from -3 s to the horizon: a speed profile (cruise, accelerate, brake, brake to a
stop, stand still) with the acceleration changing at a random instant, and a yaw rate that stays near zero or
ramps into a turn (lateral acceleration at most ``A_LAT``). The command comes from the future with the data
build's own rule (``keyobjects.ego_command``), so it means what it means in the real samples. No key objects:
the text cannot show them (the answer lists are empty).

Example:
    >>> import numpy as np
    >>> from autodrive_p3.config import CommandRule
    >>> s = synthetic_samples(3, "navsim", np.random.default_rng(0), CommandRule(2.0, 1.0))
    >>> len(s), len(s[0].history), len(s[0].future), s[0].history[-1]
    (3, 4, 8, (0.0, 0.0))
"""

from __future__ import annotations

import numpy as np

from autodrive_p3.config import CommandRule
from autodrive_p3.data.keyobjects import ego_command
from autodrive_p3.types import HISTORY, HORIZON, STEP_S, Sample

DT = 0.05
A_LAT = 1.5  # m/s^2, the world's lateral-acceleration limit on turns
IMAGE_SIZE = {"nuscenes": (448, 252), "navsim": (672, 168)}
N_FRAMES = {"nuscenes": 6, "navsim": 4}


def _profile(rng: np.random.Generator, n_steps: int, t0: int) -> tuple[float, np.ndarray]:
    """Initial speed (m/s, at -3 s) and the acceleration per 20 Hz step; the regime may change after ``t0``."""
    kind = rng.choice(["cruise", "accelerate", "brake", "stop", "standstill"], p=[0.4, 0.15, 0.15, 0.15, 0.15])
    v = float(rng.uniform(0.0, 15.0))
    acc = np.full(n_steps, float(rng.normal(0.0, 0.4)))
    # The regime changes mostly within the history (visible in it), sometimes in the future (unforeseeable,
    # as a braking lead the text cannot show): between -2.5 s and 0 s, or 0 s and +2 s.
    switch = t0 + int(rng.integers(-50, 0) if rng.random() < 0.7 else rng.integers(0, 40))
    if kind == "accelerate":
        acc[switch:] = rng.uniform(0.5, 2.0)
    elif kind == "brake":
        acc[switch:] = -rng.uniform(0.5, 2.0)
    elif kind == "stop":
        acc[switch:] = -rng.uniform(1.5, 4.0)
    elif kind == "standstill":
        v, acc[:] = 0.0, 0.0
    return v, acc


def _yaw_rates(rng: np.random.Generator, speeds: np.ndarray, t0: int) -> np.ndarray:
    """Yaw rate per step: a small drift, or a turn ramping in after a random start near the present."""
    omega = np.full(len(speeds), float(rng.normal(0.0, 0.01)))
    if rng.random() < 0.3:
        start = t0 + int(rng.integers(-20, 40))
        peak = float(rng.uniform(0.1, 0.5)) * rng.choice([-1.0, 1.0])
        ramp = np.clip((np.arange(len(speeds)) - start) / 20.0, 0.0, 1.0)
        limit = A_LAT / np.maximum(speeds, 1.0)
        omega = omega + np.clip(peak * ramp, -limit, limit)
    return omega


def motion(rng: np.random.Generator, horizon_s: float) -> dict[str, np.ndarray]:
    """One motion at 20 Hz from -3 s to ``horizon_s``, in the frame of the pose at 0 s (x right, y forward)."""
    n = int(round((3.0 + horizon_s) / DT)) + 1
    t0 = int(round(3.0 / DT))
    v0, acc = _profile(rng, n, t0)
    speeds = np.empty(n)
    speeds[0] = v0
    for i in range(1, n):
        speeds[i] = max(0.0, speeds[i - 1] + acc[i - 1] * DT)
    acc = np.diff(speeds, append=speeds[-1]) / DT  # what the clipped profile really does (no braking at rest)
    omega = _yaw_rates(rng, speeds, t0)
    heading = np.concatenate([[0.0], np.cumsum(omega[:-1] * DT)])  # counter-clockwise from +y
    x = np.concatenate([[0.0], np.cumsum(-np.sin(heading[:-1]) * speeds[:-1] * DT)])
    y = np.concatenate([[0.0], np.cumsum(np.cos(heading[:-1]) * speeds[:-1] * DT)])
    # re-express in the frame of the pose at 0 s
    c, s = np.cos(-heading[t0]), np.sin(-heading[t0])
    dx, dy = x - x[t0], y - y[t0]
    return {
        "t": (np.arange(n) - t0) * DT,
        "x": c * dx - s * dy,
        "y": s * dx + c * dy,
        "heading": heading - heading[t0],
        "speed": speeds,
        "acc": acc,
        "omega": omega,
        "i0": np.asarray(t0),
    }


def _r(v: float, nd: int = 4) -> float:
    return round(float(v), nd) + 0.0


def synthetic_samples(n: int, source: str, rng: np.random.Generator, rule: CommandRule) -> list[Sample]:
    """``n`` text-only samples of ``source``'s format (no frames on disk; ``frames`` are placeholders)."""
    horizon, n_hist = HORIZON[source], HISTORY[source]
    k = int(round(STEP_S / DT))
    out = []
    for j in range(n):
        m = motion(rng, horizon * STEP_S)
        i0 = int(m["i0"])
        fut = [i0 + k * (i + 1) for i in range(horizon)]
        # nuScenes: 6 past key frames (-3.0 .. -0.5 s); NAVSIM: 3 past + the current pose (-1.5 .. 0 s)
        past = (
            [i0 - k * (n_hist - i) for i in range(n_hist)]
            if source == "nuscenes"
            else [i0 - k * (n_hist - 1 - i) for i in range(n_hist)]
        )
        future = [(_r(m["x"][i]), _r(m["y"][i])) for i in fut]
        v, a, w = float(m["speed"][i0]), float(m["acc"][i0]), float(m["omega"][i0])
        out.append(
            Sample(
                sample_id=f"ego-motion-{source}-{j}",
                source=source,
                split="train",
                scene="ego-motion",
                frames=("ego-motion.jpg",) * N_FRAMES[source],
                image_size=IMAGE_SIZE[source],
                speed=_r(v),
                ego_status=(_r(v), 0.0, _r(a), _r(v * w)) if source == "navsim" else (),
                history=[(_r(m["x"][i]), _r(m["y"][i])) for i in past],
                command=ego_command(future, rule),
                future=future,
                future_heading=tuple(_r(m["heading"][i]) for i in fut) if source == "navsim" else (),
            )
        )
    return out
