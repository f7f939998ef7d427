"""Hand-built ``p3-metric-case/1`` scenes for the PDM scorer tests and benchmark.

A straight road along +x: our roadblock RB0 (y in [-3.5, 3.5]) with the right lane L0 (y in [-3.5, 0], the ego's
lane, centreline y = -1.75) and the left lane L1 (y in [0, 3.5]), both on the route; an oncoming roadblock RB1 with
lane L2 (y in [3.5, 7], off the route); an intersection X0 with its lane connector C0 at x in [90, 110]. The ego
starts at the origin (rear axle at (0, -1.75)), heading +x.
"""

from __future__ import annotations

import copy

import numpy as np

Y0 = -1.75  # ego lane centre


def rect(x0: float, x1: float, y0: float, y1: float) -> list[list[float]]:
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


def straight(v: float, n: int = 8, dt: float = 0.5, dy: float = 0.0) -> list[list[float]]:
    """8 relative poses at constant speed v (m/s), ending dy to the left (linear ramp)."""
    return [[v * dt * (k + 1), dy * (k + 1) / n, 0.0] for k in range(n)]


def base_case(v: float = 10.0, token: str = "tok0", x: float = 0.0, y: float = Y0, **overrides) -> dict:
    """A valid case: ego at speed v at (x, y) heading +x, PDM reference and human at constant speed, no objects."""
    case = {
        "schema": "p3-metric-case/1",
        "token": token,
        "ego": {"x": x, "y": y, "heading": 0.0, "vx": v, "vy": 0.0, "ax": 0.0, "ay": 0.0, "tire_angle": 0.0},
        "map": [
            {"id": "RB0", "layer": "ROADBLOCK", "polygon": rect(-60, 90, -3.5, 3.5)},
            {"id": "L0", "layer": "LANE", "polygon": rect(-60, 90, -3.5, 0.0)},
            {"id": "L1", "layer": "LANE", "polygon": rect(-60, 90, 0.0, 3.5)},
            {"id": "RB1", "layer": "ROADBLOCK", "polygon": rect(-60, 90, 3.5, 7.0)},
            {"id": "L2", "layer": "LANE", "polygon": rect(-60, 90, 3.5, 7.0)},
            {"id": "X0", "layer": "INTERSECTION", "polygon": rect(90, 110, -3.5, 7.0) + [[90, 2.0]]},  # 5 points
            {"id": "C0", "layer": "LANE_CONNECTOR", "polygon": rect(90, 110, -3.5, 0.0)},
            {"id": "RB2", "layer": "ROADBLOCK", "polygon": rect(110, 250, -3.5, 3.5)},
            {"id": "L3", "layer": "LANE", "polygon": rect(110, 250, -3.5, 0.0)},
        ],
        "route_lane_ids": ["L0", "L1", "C0", "L3"],
        "centerline": [[x, Y0, 0.0] for x in np.arange(-60.0, 251.0, 1.0).tolist()],
        "objects": [],
        "red_lights": [],
        "pdm_reference": straight(v),
        "human_trajectory": straight(v),
        "past_human": [[t, x + v * t, y, 0.0, v, 0.0, 0.0, 0.0] for t in (-1.5, -1.0, -0.5, 0.0)],
    }
    case.update(copy.deepcopy(overrides))
    return case


def obj(token: str, x: float, y: float, vx: float = 0.0, kind: str = "VEHICLE", steps=range(51), vy=0.0, **kw):
    """An object (default 4.5 x 2 m, heading 0) moving at constant velocity (vx, vy) from (x, y) at step 0."""
    length, width = kw.get("length", 4.5), kw.get("width", 2.0)
    heading = kw.get("heading", 0.0)
    states = [[s, x + vx * 0.1 * s, y + vy * 0.1 * s, heading, vx, vy] for s in steps]
    return {"track_token": token, "type": kind, "length": length, "width": width, "height": 1.5, "states": states}


def random_case(seed: int) -> tuple[dict, np.ndarray]:
    """A random case (random objects and speed) and a random candidate trajectory (8, 3)."""
    rng = np.random.default_rng(seed)
    v = float(rng.uniform(0.0, 15.0))
    objects = [
        obj(
            f"o{i}",
            float(rng.uniform(-20, 80)),
            float(rng.uniform(-5, 6)),
            float(rng.uniform(-3, 12)),
            kind=str(rng.choice(["VEHICLE", "PEDESTRIAN", "TRAFFIC_CONE"])),
        )
        for i in range(int(rng.integers(0, 8)))
    ]
    case = base_case(v, token=f"rand{seed}", objects=objects)
    t = 0.5 * np.arange(1, 9)
    acc = rng.uniform(-3, 2)
    x = np.maximum.accumulate(np.maximum(v * t + 0.5 * acc * t**2, 0.0))
    y = rng.uniform(-3, 3) * (t / 4.0) ** 2
    heading = np.arctan2(np.gradient(y), np.maximum(np.gradient(x), 1e-3)) * (x[-1] > 1)
    return case, np.stack([x, y, heading], axis=1)
