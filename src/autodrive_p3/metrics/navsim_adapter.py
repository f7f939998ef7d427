"""Convert a real navsim ``MetricCache`` into a ``p3-metric-case/1`` dict (optional; needs navsim + nuplan-devkit).

navsim and nuplan-devkit are not on the package registry (install both from source); nothing here imports them at
module level, so this file imports without them. Usage where they are installed::

    import lzma, pickle
    from autodrive_p3.metrics.navsim_adapter import case_from_metric_cache
    cache = pickle.loads(lzma.decompress(open(".../metric_cache.pkl", "rb").read()))
    case = case_from_metric_cache(cache, token)

What is carried over, and the approximations this schema implies (documented, not tested: no navsim here):

* ego: the rear-axle pose, velocity, acceleration, tire angle, angular velocity/acceleration, steering rate.
* map: every drivable-area polygon with its nuPlan layer name (exterior ring only; holes are dropped).
* centerline: the PDMPath discrete path (x, y, heading).
* objects: the observation's per-0.1 s detections (v2 caches: 0..4 s; v1.1 caches: 0..5 s), box centre, size,
  heading and velocity (0 for static objects), each object at the steps it is present.
* red lights: the ``red_light_<lane connector id>`` polygons of the v2 observation, per step.
* pdm_reference: the PDM-Closed trajectory sampled at 0.5 s and made relative to the rear axle. navsim samples it
  directly at 0.1 s; this schema re-interpolates 8 poses like a candidate (the project's stated convention), so the
  reference's simulated states, and hence EP normalisation, can differ slightly from navsim's (measured with a
  smooth 0.1 s PDM trajectory: EP max |d| 0.0012, score 5e-4, other sub-metrics equal; docs/pdms.md). Checked
  against navsim v1.1 and main caches built from synthetic cases: the adapted cases score exactly as navsim.
* human_trajectory / past_human: from the v2 cache (for a v1.1 cache, or a synthetic scene without a human
  trajectory, the PDM reference and the current state stand in; only v2's human filter and HC read them).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from autodrive_p3.metrics.metric_case import SCHEMA, validate_case
from autodrive_p3.metrics.navsim_sim import wrap

STEP_S = 0.1


def _relative(origin: tuple[float, float, float], poses: np.ndarray) -> list[list[float]]:
    x0, y0, h0 = origin
    c, s = np.cos(h0), np.sin(h0)
    dx, dy = poses[:, 0] - x0, poses[:, 1] - y0
    rel = np.stack([c * dx + s * dy, -s * dx + c * dy, wrap(poses[:, 2] - h0)], axis=1)
    return rel.tolist()


def _ego_row(state: Any) -> list[float]:
    """[t, x, y, heading, vx, vy, ax, ay] of a nuPlan EgoState (time in s, absolute)."""
    d = state.dynamic_car_state
    v, a = d.rear_axle_velocity_2d, d.rear_axle_acceleration_2d
    ra = state.rear_axle
    return [state.time_point.time_s, ra.x, ra.y, ra.heading, v.x, v.y, a.x, a.y]


def _objects(observation: Any) -> list[dict]:
    """Per-step boxes: v2 observations keep their DetectionsTracks; v1.1 ones only polygons per step (the box pose
    is read back from the polygon corners FL, RL, RR, FR; velocity and type from the track's first occurrence, which
    is all the scorer reads)."""
    objects: dict[str, dict] = {}

    def add(token, kind, box, step, x, y, heading, vx, vy):
        rec = objects.setdefault(
            token,
            {
                "track_token": token,
                "type": kind,
                "length": box.length,
                "width": box.width,
                "height": box.height,
                "states": [],
            },
        )
        rec["states"].append([step, x, y, heading, vx, vy])

    frames = getattr(observation, "_detections_tracks", None)
    if frames is not None:
        for step, frame in enumerate(frames):
            for obj in frame.tracked_objects.tracked_objects:
                vel = getattr(obj, "velocity", None)  # Agents have one, static objects do not
                c = obj.box.center
                add(
                    obj.track_token,
                    obj.tracked_object_type.name,
                    obj.box,
                    step,
                    c.x,
                    c.y,
                    c.heading,
                    vel.x if vel is not None else 0.0,
                    vel.y if vel is not None else 0.0,
                )
        return list(objects.values())
    unique = observation.unique_objects
    for step, occ in enumerate(observation._occupancy_maps):
        for token, poly in zip(occ.tokens, occ._geometries, strict=True):
            if token.startswith(observation.red_light_token):
                continue
            first = unique[token]
            fl, rl = np.asarray(poly.exterior.coords)[[0, 1], :2]
            centre = np.asarray(poly.exterior.coords)[:4, :2].mean(axis=0)
            vel = getattr(first, "velocity", None)
            add(
                token,
                first.tracked_object_type.name,
                first.box,
                step,
                *centre,
                float(np.arctan2(*(fl - rl)[::-1])),
                vel.x if vel is not None else 0.0,
                vel.y if vel is not None else 0.0,
            )
    return list(objects.values())


def case_from_metric_cache(cache: Any, token: str) -> dict:
    """A validated ``p3-metric-case/1`` dict from a navsim ``MetricCache`` (v1.1 or v2 layout)."""
    ego = cache.ego_state
    dyn = ego.dynamic_car_state
    ra = ego.rear_axle
    origin = (ra.x, ra.y, ra.heading)
    t0 = ego.time_point.time_s

    dmap = cache.drivable_area_map
    map_rows = []
    for tok, layer, poly in zip(dmap.tokens, dmap.map_types, dmap._geometries, strict=True):
        ring = np.asarray(poly.exterior.coords)[:-1, :2]
        map_rows.append({"id": str(tok), "layer": layer.name, "polygon": ring.tolist()})

    objects = _objects(cache.observation)
    red: dict[str, list[int]] = {}
    for step, (tokens, _) in enumerate(getattr(cache.observation, "_occupancy_maps_tl", None) or []):
        for tl in tokens:
            red.setdefault(tl.split("red_light_", 1)[1], []).append(step)

    pdm_times = [cache.trajectory.start_time.time_us + int(0.5e6 * k) for k in range(1, 9)]
    pdm = cache.trajectory.get_state_at_times([type(ego.time_point)(t) for t in pdm_times])
    pdm_rel = _relative(origin, np.array([[s.rear_axle.x, s.rear_axle.y, s.rear_axle.heading] for s in pdm]))
    human = getattr(cache, "human_trajectory", None)
    human_rel = np.asarray(human.poses, dtype=np.float64).tolist() if human is not None else pdm_rel
    past = getattr(cache, "past_human_trajectory", None)
    past_rows = [_ego_row(s) for s in past.get_sampled_trajectory()] if past is not None else [_ego_row(ego)]
    for row in past_rows:
        row[0] = round(row[0] - t0, 6)

    case = {
        "schema": SCHEMA,
        "token": token,
        "ego": {
            "x": ra.x,
            "y": ra.y,
            "heading": ra.heading,
            "vx": dyn.rear_axle_velocity_2d.x,
            "vy": dyn.rear_axle_velocity_2d.y,
            "ax": dyn.rear_axle_acceleration_2d.x,
            "ay": dyn.rear_axle_acceleration_2d.y,
            "tire_angle": ego.tire_steering_angle,
            "yaw_rate": dyn.angular_velocity,
            "yaw_acc": dyn.angular_acceleration,
            "steering_rate": dyn.tire_steering_rate,
        },
        "map": map_rows,
        "route_lane_ids": [str(i) for i in cache.route_lane_ids],
        "centerline": [[p.x, p.y, p.heading] for p in cache.centerline.discrete_path],
        "objects": objects,
        "red_lights": [{"lane_connector_id": k, "steps": v} for k, v in red.items()],
        "pdm_reference": pdm_rel,
        "human_trajectory": human_rel,
        "past_human": past_rows,
    }
    if getattr(cache, "log_name", None):
        case["log_name"] = cache.log_name
        case["timestamp"] = cache.timepoint.time_s
        case["scene_type"] = cache.scene_type.name
    return validate_case(case)
