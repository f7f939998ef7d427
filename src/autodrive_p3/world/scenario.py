"""Scene generation: a road layout, the ego's route and intention, and the traffic around it, from one seed.

A scene is drawn around an *intention* of the ego (``straight``, ``left``, ``right``, ``stop``) with the
probabilities of ``knobs.command_mix``; each intention is realised by a cause the cameras can see:

* ``left`` / ``right``: a turn at a signalised intersection on green, or a curved road;
* ``stop``: a red light, a lead car braking to a stop, a broken-down vehicle blocking the lane, or a pedestrian
  crossing in front;
* ``straight``: a free road, a slower vehicle ahead, or an intersection crossed on green.

Background traffic (all lanes, both directions), parked cars on the shoulders, cyclists near the kerb and
pedestrians on the sidewalks follow ``knobs`` densities. Nothing here depends on other scenes: scene ``i`` is a
pure function of ``(seed, source, i)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from autodrive_p3.world.agents import B_COMF, DIMENSIONS, S0, Actor
from autodrive_p3.world.roads import (
    LANE_WIDTH,
    Polyline,
    RoadMap,
    intersection_road,
    linear_road,
    transform_map,
)

VEHICLE_MIX = {"car": 0.78, "truck": 0.09, "bus": 0.05, "motorcycle": 0.08}
# Ego vehicle: nuScenes (Renault Zoe-like, ST-P3 ego box) and NAVSIM (nuPlan Pacifica) footprints; centre offset is
# rear axle -> box centre.
EGO = {
    "nuscenes": {"length": 4.084, "width": 1.85, "height": 1.56, "centre_offset": 1.3, "wheel_base": 2.588},
    "navsim": {"length": 5.176, "width": 2.297, "height": 1.777, "centre_offset": 1.461, "wheel_base": 3.089},
}


@dataclass
class Scene:
    """A generated scene: map, actors (index 0 = ego), ego route lane ids, and what was intended."""

    name: str
    map: RoadMap
    actors: list[Actor]
    route: list[str]
    intention: str
    cause: str
    duration_s: float
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def ego(self) -> Actor:
        return self.actors[0]


def _pick(rng: np.random.Generator, mix: dict[str, float]) -> str:
    keys = sorted(mix)
    p = np.array([mix[k] for k in keys], dtype=float)
    return keys[int(rng.choice(len(keys), p=p / p.sum()))]


def intention_of(mix: dict[str, float], index: int) -> str:
    """The intention of scene ``index``: first one scene of every intention with weight (heaviest first), then a
    deterministic sequence whose running shares follow ``mix`` as closely as possible (largest remainder), so even
    a handful of scenes covers every intention.

    >>> [intention_of({"left": 0.1, "right": 0.1, "stop": 0.3, "straight": 0.5}, i) for i in range(6)]
    ['straight', 'stop', 'left', 'right', 'straight', 'straight']
    """
    keys = sorted(mix)
    w = np.array([mix[k] for k in keys], dtype=float)
    w = w / w.sum()
    first = [int(i) for i in np.argsort(-w, kind="stable") if w[i] > 0]
    counts = np.zeros(len(keys))
    pick = 0
    for i in range(index + 1):
        pick = first[i] if i < len(first) else int(np.argmax(w * (i + 1) - counts))
        counts[pick] += 1
    return keys[pick]


def _dims(rng: np.random.Generator, cls: str) -> tuple[float, float, float]:
    length, width, height = DIMENSIONS[cls]
    f = rng.uniform(0.9, 1.1)
    return round(length * f, 3), round(width * rng.uniform(0.95, 1.05), 3), round(height * rng.uniform(0.95, 1.05), 3)


def _stop_lines(m: RoadMap, route: list[str]) -> list[tuple[float, str]]:
    out, s = [], 0.0
    for lid in route:
        lane = m.lanes[lid]
        if lane.light is not None:
            out.append((s, lane.light))
        s += lane.path.length
    return out


def _random_route(m: RoadMap, rng: np.random.Generator, start: str) -> list[str]:
    route = [start]
    while m.lanes[route[-1]].successors and len(route) < 4:
        route.append(m.lanes[route[-1]].successors[int(rng.integers(len(m.lanes[route[-1]].successors)))])
    return route


@dataclass
class _Plan:
    """What a scene is about, drawn first: the ego's intention, the cause that realises it, and the timing."""

    duration: float
    intention: str
    n_lanes: int
    limit: float
    v_init: float
    cause: str
    waiting: bool  # a stop scene whose ego already waits behind its cause
    t_event: float  # s, when the ego reaches the turn / light / lead
    arrive_dist: float  # m, front bumper to the event point at t = 0
    ego_lane_idx: int
    shoulder: bool


def _plan(knobs: Any, rng: np.random.Generator, index: int) -> _Plan:
    duration = knobs.keyframes * 0.5
    intention = intention_of(dict(knobs.command_mix), index)
    n_lanes = int(rng.integers(knobs.lanes_min, knobs.lanes_max + 1))
    limit = float(rng.uniform(*knobs.speed_limit))
    v_init = limit * float(rng.uniform(0.75, 1.0))
    causes = {
        "left": ["intersection_turn", "intersection_turn", "curve"],
        "right": ["intersection_turn", "intersection_turn", "curve"],
        "stop": ["red_light", "lead_brakes", "blocked", "pedestrian"],
        "straight": ["free", "slower_lead", "intersection_green", "gentle_curve"],
    }[intention]
    cause = causes[int(rng.integers(len(causes)))]
    waiting = False
    if intention == "stop":
        # Stop scenes: half the time the ego already waits behind the cause (a red light, a queue, a blocking
        # vehicle, pedestrians on a crossing); otherwise it arrives slowly and comes to rest early in the scene.
        waiting = bool(rng.random() < 0.5)
        v_init = 0.0 if waiting else limit * float(rng.uniform(0.35, 0.6))
        arrive_dist = v_init**2 / (2 * B_COMF) + 1.0
        t_event = v_init / B_COMF
    else:
        t_event = float(rng.uniform(0.3, 0.6)) * duration  # when the ego reaches the turn / light / lead
        arrive_dist = v_init * t_event  # front bumper to the event point at t = 0
    lane_draw = int(rng.integers(n_lanes))  # drawn for every intention (the random stream stays the same)
    ego_lane_idx = {"left": 0, "right": n_lanes - 1}.get(intention, lane_draw)
    shoulder = bool(rng.random() < 0.6)
    return _Plan(
        duration, intention, n_lanes, limit, v_init, cause, waiting, t_event, arrive_dist, ego_lane_idx, shoulder
    )


def _road(plan: _Plan, rng: np.random.Generator) -> tuple[RoadMap, list[str], float, set[str]]:
    """The local road (ego-centred frame), the ego's route, the event's arc length on it, lanes left empty."""
    intention, cause, n_lanes, limit = plan.intention, plan.cause, plan.n_lanes, plan.limit
    no_spawn: set[str] = set()
    if cause.startswith("intersection") or cause == "red_light":
        arm = 140.0
        green, yellow = float(rng.uniform(10, 16)), 3.0
        cycle = (green, yellow, green + yellow + 2.0)
        # Cycle position at the ego's arrival (c counts from the start of green): inside green, just turned red,
        # or anywhere in red for an ego already waiting (the light may turn green during the scene).
        if plan.waiting and cause == "red_light":
            c_arr = float(rng.uniform(green + yellow, 2 * (green + yellow)))
        elif cause == "red_light":
            c_arr = float(rng.uniform(green + yellow + 0.5, green + yellow + 3.0))
        else:
            c_arr = float(rng.uniform(min(2.0, green - 4), green - 3.0))
        local = intersection_road(n_lanes, arm, False, limit, cycle, phase=plan.t_event - c_arr)
        inbound = [
            lid
            for lid, ln in local.lanes.items()
            if ln.layer == "LANE" and _arm_of(ln.path) == 2 and _inbound(ln.path)
        ]
        inbound.sort(key=lambda lid: -abs(local.lanes[lid].path.xy[0, 1]))  # leftmost (nearest centre) last
        inbound = inbound[::-1]
        start = inbound[plan.ego_lane_idx]
        turn = intention if intention in ("left", "right") else "straight"
        conn = next(c for c in local.lanes[start].successors if local.lanes[c].turn == turn)
        route = [start, conn, local.lanes[conn].successors[0]]
        s_event = local.lanes[start].path.length
        if turn == "left":  # no oncoming traffic to wait for: the turn happens within the scene
            no_spawn = {lid for lid, ln in local.lanes.items() if ln.layer == "LANE" and _arm_of(ln.path) == 0}
    else:
        length = 260.0
        angle = 0.0
        if cause == "curve":
            angle = float(rng.uniform(1.2, 1.6)) * (1 if intention == "left" else -1)
        elif cause == "gentle_curve":
            angle = float(rng.uniform(-0.3, 0.3))
        local = linear_road(n_lanes, length, angle, plan.shoulder, limit)
        fwd = [lid for lid, ln in local.lanes.items() if abs(ln.path.yaw[0]) < math.pi / 2]
        fwd.sort(key=lambda lid: -local.lanes[lid].path.xy[0, 1])  # nearest the centre line first
        route = [fwd[plan.ego_lane_idx]]
        s_event = length / 3 + (length / 6 if cause == "curve" else 0.0)
    return local, route, s_event, no_spawn


class _Cast:
    """The scene's actors in order of creation (index 0 = the ego); :meth:`add` draws an agent's size."""

    def __init__(self, rng: np.random.Generator, ego: Actor) -> None:
        self.rng, self.actors, self._uid = rng, [ego], iter(range(1, 10_000))

    def add(self, cls, path, s, v, v0, behaviour="drive", **kw) -> Actor:
        length_, width_, height_ = _dims(self.rng, cls)
        self.actors.append(
            Actor(f"a{next(self._uid)}", cls, length_, width_, height_, path, s, v, v0, behaviour, **kw)
        )
        return self.actors[-1]


def _add_cause(cast: _Cast, plan: _Plan, ego_path: Polyline, front0: float) -> None:
    """The actor(s) that make the intention visible: a lead vehicle, a blocking vehicle, crossing pedestrians."""
    rng, cause, v_init, limit, waiting = cast.rng, plan.cause, plan.v_init, plan.limit, plan.waiting
    if cause in ("lead_brakes", "slower_lead"):
        gap = v_init * float(rng.uniform(1.5, 2.5)) + 6.0
        cls = "car" if cause == "lead_brakes" else _pick(rng, {"truck": 0.35, "bus": 0.25, "car": 0.2, "bicycle": 0.2})
        v_lead = v_init if cause == "lead_brakes" else limit * float(rng.uniform(0.3, 0.6))
        if cls == "bicycle":
            v_lead = float(rng.uniform(4.0, 6.0))
        if waiting:  # a queue: the lead stands in front of the ego and drives off later (or not)
            gap, v_lead = S0 + float(rng.uniform(0.0, 1.0)), 0.0
        lead = cast.add(cls, ego_path, front0 + gap + DIMENSIONS[cls][0] / 2, v_lead, v_lead if not waiting else limit)
        if cause == "lead_brakes" and waiting:
            lead.go_t = float(rng.uniform(0.5, 1.5)) * plan.duration
        elif cause == "lead_brakes":
            lead.stop_t = float(rng.uniform(0.0, 0.2)) * plan.duration
    elif cause == "blocked":
        cls = _pick(rng, {"car": 0.6, "truck": 0.3, "bus": 0.1})
        cast.add(cls, ego_path, front0 + plan.arrive_dist + S0 + DIMENSIONS[cls][0] / 2, 0.0, 0.0, "stopped")
    elif cause == "pedestrian":
        # One to three pedestrians crossing in front of the ego, the first already on the road.
        s_cross = front0 + plan.arrive_dist + 3.0
        cx, cy, cyaw = ego_path.pose(s_cross)
        side = 1.0 if rng.random() < 0.5 else -1.0
        n = np.array([-math.sin(cyaw), math.cos(cyaw)]) * side
        far = (2 * plan.n_lanes + 1) * LANE_WIDTH + 6.0
        v_ped = float(rng.uniform(1.1, 1.5))
        for j in range(int(rng.integers(1, 4))):
            start_off = 2.5 + float(rng.uniform(0.0, 1.0)) + 1.6 * j
            p0 = np.array([cx, cy]) - n * start_off + np.array([math.cos(cyaw), math.sin(cyaw)]) * rng.uniform(-1, 1)
            cross = Polyline.from_points([p0, p0 + n * (start_off + far)])
            cast.add("pedestrian", cross, 0.0, v_ped, v_ped * float(rng.uniform(0.9, 1.1)), "walk")


def _add_background(
    cast: _Cast, plan: _Plan, knobs: Any, m: RoadMap, start: str, no_spawn: set[str], s0: float, front0: float
) -> None:
    """Traffic on every lane, parked cars on the shoulders, pedestrians on the sidewalks."""
    rng, cause, limit, v_init = cast.rng, plan.cause, plan.limit, plan.v_init
    for lid, lane in m.lanes.items():
        if lane.layer != "LANE" or lid in no_spawn:
            continue
        if (cause.startswith("intersection") or cause == "red_light") and not _inbound_global(lane, m):
            continue  # spawn only on inbound lanes; they flow through the intersection
        mean_gap = 100.0 / max(knobs.traffic_density, 1e-3)
        s = float(rng.exponential(mean_gap))
        route_l = _random_route(m, rng, lid)
        path = m.route_path(route_l)
        while s < lane.path.length - 5:
            cls = _pick(rng, VEHICLE_MIX)
            at_junction = cause.startswith("intersection") or cause == "red_light"
            if lid == start and (abs(s - s0) < 12.0 + v_init * 1.5 or (at_junction and s > s0)):
                # Keep the ego's own lane clear right around it, and ahead of it at a junction, so that what
                # the ego does there is caused by the light, the turn or the scene's cause, not by chance traffic.
                s += mean_gap * 0.5
                continue
            v = limit * float(rng.uniform(0.85, 1.05))
            agent = cast.add(cls, path, s, v, v, stop_lines=_stop_lines(m, route_l))
            if lid == start and s > s0:
                agent.v = agent.v0 = limit  # traffic in the ego lane ahead does not hold the ego up
            s += DIMENSIONS[cls][0] + float(rng.exponential(mean_gap)) + 8.0
    for sh in m.shoulders:
        s = float(rng.exponential(100.0 / max(knobs.parked_density, 1e-3)))
        while s < sh.length - 5:
            cast.add(_pick(rng, {"car": 0.85, "truck": 0.15}), sh, s, 0.0, 0.0, "parked")
            s += 7.0 + float(rng.exponential(100.0 / max(knobs.parked_density, 1e-3)))
    for walk in m.sidewalks:
        s = float(rng.exponential(100.0 / max(knobs.pedestrian_density, 1e-3)))
        while s < walk.length - 2:
            v = float(rng.uniform(0.9, 1.6)) * (1 if rng.random() < 0.85 else 0.0)
            cast.add("pedestrian", walk, s, v, v, "walk", lat=float(rng.uniform(-0.8, 0.8)))
            s += float(rng.exponential(100.0 / max(knobs.pedestrian_density, 1e-3))) + 1.0


def generate_scene(knobs: Any, source: str, seed: int, index: int, name: str) -> Scene:
    """Draw scene ``index`` of ``source`` (nuscenes|navsim). ``knobs``: the source's world config section.

    In this order (one random stream, so the order is part of the scene): the plan (:func:`_plan`), the road
    (:func:`_road`), the ego's placement, the cause (:func:`_add_cause`), the background (:func:`_add_background`).
    """
    rng = np.random.default_rng([seed, 0 if source == "nuscenes" else 1, index])
    plan = _plan(knobs, rng, index)
    local, route, s_event, no_spawn = _road(plan, rng)
    # Ego starts so that its front bumper reaches the event point near t_event.
    e = EGO[source]
    s0 = max(5.0, s_event - plan.arrive_dist - e["centre_offset"] - e["length"] / 2)
    if plan.cause == "curve":
        s0 = max(5.0, s0 - 20.0)
    pose = (float(rng.uniform(-500, 500)), float(rng.uniform(-500, 500)), float(rng.uniform(-math.pi, math.pi)))
    m = transform_map(local, pose)
    ego_path = m.route_path(route)
    ego = Actor(
        "ego",
        "car",
        e["length"],
        e["width"],
        e["height"],
        ego_path,
        s0,
        plan.v_init,
        plan.limit,
        stop_lines=_stop_lines(m, route),
        centre_offset=e["centre_offset"],
    )
    cast = _Cast(rng, ego)
    front0 = s0 + e["centre_offset"] + e["length"] / 2
    _add_cause(cast, plan, ego_path, front0)
    _add_background(cast, plan, knobs, m, route[0], no_spawn, s0, front0)
    if rng.random() < knobs.cyclist_rate:  # a cyclist near the kerb of the ego's lane
        cls = "bicycle" if rng.random() < 0.7 else "motorcycle"
        v = float(rng.uniform(3.5, 6.0))
        cast.add(cls, ego_path, front0 + float(rng.uniform(10, 40)), v, v, lat=-(LANE_WIDTH / 2 - 0.7))
    return Scene(
        name,
        m,
        _drop_overlaps(cast.actors),
        route,
        plan.intention,
        plan.cause,
        plan.duration,
        {"speed_limit": plan.limit, "buildings": _buildings(m, rng)},
    )


def _buildings(m: RoadMap, rng: np.random.Generator) -> list[tuple[float, float, float, float, float, float]]:
    """Decor boxes (x, y, yaw, length, width, height) set back behind the sidewalks (right of each walk path)."""
    out = []
    for walk in m.sidewalks:
        s = float(rng.uniform(8, 20))
        while s < walk.length - 10:
            length, depth, height = (float(v) for v in rng.uniform([8, 8, 6], [18, 14, 22]))
            x, y, yaw = walk.pose(s + length / 2)
            back = 2.0 + depth / 2 + float(rng.uniform(0, 4))
            out.append((x + back * math.sin(yaw), y - back * math.cos(yaw), yaw, length, depth, height))
            s += length + float(rng.uniform(2, 12))
    return out


def _arm_of(path: Polyline) -> int:
    """Arm index (0 E, 1 N, 2 W, 3 S) of a local-frame lane from the direction of its farthest point."""
    far = path.xy[np.argmax(np.hypot(path.xy[:, 0], path.xy[:, 1]))]
    return int(round(math.atan2(far[1], far[0]) / (math.pi / 2))) % 4


def _inbound(path: Polyline) -> bool:
    return float(np.hypot(*path.xy[-1])) < float(np.hypot(*path.xy[0]))


def _inbound_global(lane, m: RoadMap) -> bool:
    return any(m.lanes[s].layer == "LANE_CONNECTOR" for s in lane.successors)


def _drop_overlaps(actors: list[Actor]) -> list[Actor]:
    """Remove agents whose footprint starts overlapping an earlier actor (the ego and the cause come first)."""
    kept: list[Actor] = []
    placed: list[tuple[np.ndarray, float]] = []  # each kept actor's centre and half diagonal, computed once
    for a in actors:
        p = a.pose()
        r = 0.5 * math.hypot(a.length, a.width)
        if all(math.hypot(*(p[:2] - kp)) > r + kr + 0.5 for kp, kr in placed):
            kept.append(a)
            placed.append((p[:2], 0.5 * math.hypot(a.length, a.width)))
    return kept
