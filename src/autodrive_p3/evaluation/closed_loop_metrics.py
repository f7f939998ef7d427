"""Closed-loop metrics of one episode and of a policy's episodes; the driving score (docs/closed-loop.md).

Per episode, over the control part (after the 1.5 s warm-up), at 10 Hz:

* **collisions**: the ego's footprint overlaps an actor's (each actor counted once, at first contact). *At fault*
  unless the ego stands (< 0.1 m/s) or the other is behind the ego's rear bumper (it ran into the ego).
* **drivable area**: a footprint corner outside the union of roadblocks, intersections and parking areas;
  ``offroad_rate`` = share of steps, ``offroad_events`` = times the ego left it.
* **red lights**: the ego's front bumper passes a route stop line by more than 1 m while that light is red (on
  its route, within a lane width of the centreline); less is the tracker's creep coming to a stop.
* **route completion**: on-road progress along the route / the world's own expert's progress in the same time
  (CARLA: the part of the route driven off-road does not count), clipped to [0, 1]; 1 when the expert stands.
  ``progress_ratio`` (unclipped, off-road included) is the progress against the expert. Progress is the ego's
  arc length along the route, counted only while the ego is within a lane width of it.
* **time to collision**: at each decision, the ego and every actor ahead of it moved at constant velocity for
  0.25..3 s; the first overlap is the TTC; ``ttc_rate`` = share of decisions (ego moving) under 1 s.
* **comfort**: NAVSIM v1.1's comfort checks (``metrics.navsim_comfort.comfort_v1``) on every 4 s window of the
  executed states, 0.5 s apart; ``comfort_rate`` = share that pass.
* **driving score** (CARLA leaderboard / Bench2Drive): ``route_completion x prod_i penalty_i ** count_i`` over
  at-fault collisions with pedestrians / cyclists (0.5), vehicles (0.6) and red lights run (0.7)
  (``closed_loop.penalties``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import shapely

from autodrive_p3.boxes import box_corners
from autodrive_p3.config import ClosedLoopPenaltiesConfig
from autodrive_p3.evaluation.closed_loop import DECISION_STEPS, WARMUP_STEPS
from autodrive_p3.metrics import navsim_sim
from autodrive_p3.metrics.navsim_comfort import comfort_v1
from autodrive_p3.world.roads import LANE_WIDTH, RoadMap

STANDING_MPS = 0.1  # an ego slower than this is hit, it does not hit
# A front bumper this far past a red stop line runs it: less is the creep of NAVSIM's tracker coming to a stop
# (measured: the tracked expert stops 0.30-0.35 m past the line where the world's driver stops 0.43 m before it).
RED_LIGHT_TOLERANCE_M = 1.0
TTC_TAUS = np.arange(1, 13) * 0.25  # s
TTC_THRESHOLD_S = 1.0
COMFORT_WINDOW = navsim_sim.NUM_STEPS + 1  # 4 s of states, as the PDM scorer checks a proposal
VRU = ("pedestrian", "bicycle")


def drivable_area(m: RoadMap) -> shapely.Geometry:
    """The union of the map's roadblocks (and connectors), intersections and parking areas, prepared."""
    polys = [shapely.Polygon(p) for _, p in m.roadblocks.values()]
    polys += [shapely.Polygon(p) for _, layer, p in m.areas if layer in ("INTERSECTION", "CARPARK_AREA")]
    area = shapely.union_all([p.buffer(0) for p in polys])
    shapely.prepare(area)
    return area


def ego_corners(ego: np.ndarray) -> np.ndarray:
    """float[T, 4, 2] footprint corners of rear-axle states float[T, 11] (NAVSIM's ego box)."""
    h = ego[:, navsim_sim.H]
    cx = ego[:, navsim_sim.X] + navsim_sim.REAR_AXLE_TO_CENTER * np.cos(h)
    cy = ego[:, navsim_sim.Y] + navsim_sim.REAR_AXLE_TO_CENTER * np.sin(h)
    return box_corners(cx, cy, h, navsim_sim.LENGTH, navsim_sim.WIDTH)


def _collisions(rec, start: int) -> list[dict[str, Any]]:
    ego = rec.ego[start:]
    corners = ego_corners(ego)
    centre = corners.mean(1)
    others = rec.poses[start:, 1:]
    dims = rec.dims[1:]
    reach = 0.5 * (math.hypot(navsim_sim.LENGTH, navsim_sim.WIDTH) + np.hypot(dims[:, 0], dims[:, 1]))
    t_idx, a_idx = np.nonzero(np.hypot(*(others[..., :2] - centre[:, None]).transpose(2, 0, 1)) < reach[None])
    hits: dict[int, dict[str, Any]] = {}
    if not len(t_idx):
        return []
    ego_polys = shapely.polygons(corners[t_idx])
    p = others[t_idx, a_idx]
    other_polys = shapely.polygons(box_corners(p[:, 0], p[:, 1], p[:, 2], dims[a_idx, 0], dims[a_idx, 1]))
    for t, a, hit in zip(t_idx, a_idx, shapely.intersects(ego_polys, other_polys), strict=True):
        if not hit or a in hits:
            continue
        h = ego[t, navsim_sim.H]
        rel = others[t, a, :2] - centre[t]
        along = rel[0] * math.cos(h) + rel[1] * math.sin(h)  # the other's centre along the ego's heading
        behind = along < -navsim_sim.HALF_LENGTH
        v = float(ego[t, navsim_sim.VX])
        hits[int(a)] = {
            "step": int(start + t), "actor": int(a + 1), "cls": rec.cls[a + 1], "ego_speed": v,
            "at_fault": bool(abs(v) >= STANDING_MPS and not behind),
        }  # fmt: skip
    return sorted(hits.values(), key=lambda c: c["step"])


def _ttc(rec, start: int, every: int) -> np.ndarray:
    """float[D] time to collision (inf: none within 3 s) at each decision step."""
    out = []
    for k in range(start, len(rec.ego), every):
        e = rec.ego[k]
        v, h = float(e[navsim_sim.VX]), float(e[navsim_sim.H])
        if v < STANDING_MPS:
            out.append(math.inf)
            continue
        c = ego_corners(e[None])[0].mean(0)
        rel = rec.poses[k, 1:, :2] - c
        along = rel[:, 0] * math.cos(h) + rel[:, 1] * math.sin(h)
        dist = np.hypot(rel[:, 0], rel[:, 1])
        idx = np.flatnonzero((along > 0) & (dist < 3.0 * (v + 15.0)))
        ttc = math.inf
        if len(idx):
            taus = TTC_TAUS[:, None]
            ex = c[0] + v * math.cos(h) * taus
            ey = c[1] + v * math.sin(h) * taus
            ego_p = shapely.polygons(box_corners(ex, ey, np.full_like(ex, h), navsim_sim.LENGTH, navsim_sim.WIDTH))
            p, vel, d = rec.poses[k, 1 + idx], rec.vels[k, 1 + idx], rec.dims[1 + idx]
            ox, oy = p[None, :, 0] + vel[None, :, 0] * taus, p[None, :, 1] + vel[None, :, 1] * taus
            yaw = np.broadcast_to(p[None, :, 2], ox.shape)
            o_p = shapely.polygons(box_corners(ox, oy, yaw, d[None, :, 0], d[None, :, 1]))
            now = shapely.polygons(box_corners(p[:, 0], p[:, 1], p[:, 2], d[:, 0], d[:, 1]))
            touching = shapely.intersects(shapely.polygons(ego_corners(e[None]))[0], now)  # a collision, not a TTC
            hit = shapely.intersects(ego_p, o_p) & ~touching[None]
            if hit.any():
                ttc = float(TTC_TAUS[np.flatnonzero(hit.any(1))[0]])
        out.append(ttc)
    return np.array(out)


def episode_metrics(ep, penalties: ClosedLoopPenaltiesConfig) -> dict[str, Any]:
    """The metrics of one driven :class:`~autodrive_p3.evaluation.closed_loop.Episode` (JSON-ready)."""
    rec, scene, start = ep.rec, ep.scene, WARMUP_STEPS
    ego = rec.ego[start:]
    route = scene.ego.path
    s, d = route.project(ego[:, :2])
    on_route = np.abs(d) < LANE_WIDTH
    # Progress counts only near the route: far from it, the nearest route point says nothing about the goal.
    ds = np.where(on_route[1:] & on_route[:-1], np.maximum(np.diff(s), 0.0), 0.0)
    corners = ego_corners(ego)
    offroad = ~shapely.contains_xy(drivable_area(scene.map), corners[..., 0], corners[..., 1]).all(1)
    progress = float(np.sum(ds))
    onroad_progress = float(np.sum(ds[~offroad[1:]]))
    goal = ep.goal_m
    rc = 1.0 - float(offroad.mean()) if goal < 1.0 else min(1.0, onroad_progress / goal)
    # Red lights: the front bumper passes a route stop line while its light is red.
    front = s + EGO_FRONT - RED_LIGHT_TOLERANCE_M
    red = 0
    for s_line, light in scene.ego.stop_lines:
        states = rec.lights[light][start:]
        for k in np.flatnonzero((front[:-1] < s_line) & (front[1:] >= s_line)):
            red += int(states[k + 1] == "red" and on_route[k + 1])
    collisions = _collisions(rec, start)
    at_fault = [c for c in collisions if c["at_fault"]]
    n_ped = sum(c["cls"] in VRU for c in at_fault)
    n_veh = len(at_fault) - n_ped
    penalty = penalties.collision_pedestrian**n_ped * penalties.collision_vehicle**n_veh * penalties.red_light**red
    ttc = _ttc(rec, start, DECISION_STEPS)
    moving = ego[::DECISION_STEPS, navsim_sim.VX] >= STANDING_MPS
    windows = [ego[i : i + COMFORT_WINDOW] for i in range(0, len(ego) - COMFORT_WINDOW + 1, DECISION_STEPS)]
    comfort = comfort_v1(np.stack(windows)) if windows else np.ones(1)
    distance = float(np.sum(np.hypot(*np.diff(ego[:, :2], axis=0).T)))
    return {
        "episode": ep.index,
        "scene": scene.name,
        "intention": scene.intention,
        "cause": scene.cause,
        "driving_score": rc * penalty,
        "route_completion": rc,
        "infraction_penalty": penalty,
        "progress_m": progress,
        "expert_progress_m": goal,
        "progress_ratio": progress / goal if goal >= 1.0 else float(progress < 1.0),
        "distance_m": distance,
        "collisions": len(collisions),
        "collisions_at_fault": len(at_fault),
        "collisions_pedestrian": n_ped,
        "collisions_vehicle": n_veh,
        "collision_events": collisions,
        "red_light_violations": red,
        "offroad_rate": float(offroad.mean()),
        "offroad_events": int(np.sum(offroad[1:] & ~offroad[:-1]) + offroad[0]),
        "ttc_min_s": float(ttc.min()) if np.isfinite(ttc).any() else None,
        "ttc_rate": float(np.mean((ttc < TTC_THRESHOLD_S)[moving[: len(ttc)]])) if moving.any() else 0.0,
        "comfort_rate": float(np.mean(comfort)),
        "max_abs_accel": float(np.abs(ego[:, navsim_sim.AX]).max()),
        "decisions": rec.decisions,
        "fallbacks": rec.fallbacks,
    }


EGO_FRONT = navsim_sim.REAR_AXLE_TO_CENTER + navsim_sim.HALF_LENGTH  # rear axle -> front bumper (m)


def aggregate(rows: list[dict[str, Any]]) -> dict[str, float]:
    """A policy's figures over its episodes: means of the rates and scores, totals and per-km of the counts."""
    km = sum(r["distance_m"] for r in rows) / 1000.0
    decisions = sum(r["decisions"] for r in rows)
    mean = {k: float(np.mean([r[k] for r in rows])) for k in (
        "driving_score", "route_completion", "infraction_penalty", "progress_ratio", "offroad_rate", "ttc_rate",
        "comfort_rate")}  # fmt: skip
    collisions = sum(r["collisions"] for r in rows)
    at_fault = sum(r["collisions_at_fault"] for r in rows)
    return {
        **mean,
        "episodes": float(len(rows)),
        "km": km,
        "collisions": float(collisions),
        "collisions_at_fault": float(at_fault),
        "collisions_per_km": collisions / km if km > 0 else 0.0,
        "collisions_at_fault_per_km": at_fault / km if km > 0 else 0.0,
        "red_light_violations": float(sum(r["red_light_violations"] for r in rows)),
        "offroad_events": float(sum(r["offroad_events"] for r in rows)),
        "decisions": float(decisions),
        "unparsable_rate": sum(r["fallbacks"] for r in rows) / decisions if decisions else 0.0,
    }
