"""Per-case geometry for the NAVSIM scorer, built once per metric case and reused for every trajectory scored on it.

``CaseGeometry`` holds the map (one STRtree, polygon types, on-route lanes), the route centreline, the objects as
flat arrays of per-step boxes (the observation), the red-light polygons, the initial ego state, the simulated PDM
reference and past human states. Ego footprints and the map-area flags of docs/metrics.md §2.4 are
computed for a whole batch of simulated proposals with vectorised shapely 2 calls.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely import STRtree

from autodrive_p3 import boxes
from autodrive_p3.metrics import navsim_sim as sim

AGENT_TYPES = ("VEHICLE", "PEDESTRIAN", "BICYCLE")  # nuPlan AGENT_TYPES (+ EGO): collisions with these score 0
DRIVABLE_LAYERS = ("ROADBLOCK", "INTERSECTION", "CARPARK_AREA")  # navsim drivable-area types (no DRIVABLE_AREA here)
LANE_LAYERS = ("LANE", "LANE_CONNECTOR")
STOPPED_TRACK_SPEED = 5e-2  # nuPlan is_track_stopped
TTC_OFFSETS = (0, 3, 6, 9)  # TTC projections [steps of 0.1 s]
OBS_LAST_STEP = {"v1": 50, "v2": 40}  # v1 observation 0..5 s (TTC looks 1 s ahead), v2 0..4 s
# ego footprint points: FL, RL, RR, FR, centre (navsim BBCoordsIndex order)
_LON = np.array([sim.HALF_LENGTH, -sim.HALF_LENGTH, -sim.HALF_LENGTH, sim.HALF_LENGTH, 0.0])
_LAT = np.array([sim.HALF_WIDTH, sim.HALF_WIDTH, -sim.HALF_WIDTH, -sim.HALF_WIDTH, 0.0])


# Global coordinates of a scene: navsim maps span kilometres (city UTM offsets are subtracted by the adapter); beyond
# 1e7 m, doubles lose the centimetres the polygon tests need and GEOS raises.
MAX_COORD_M = 1e7


def box_corners(x, y, heading, length, width) -> np.ndarray:
    """(..., 4, 2) corners FL, RL, RR, FR of boxes centred at (x, y) (:func:`autodrive_p3.boxes.box_corners`, in
    the ring order navsim's shapely polygons are built in)."""
    return boxes.box_corners(x, y, heading, length, width)[..., [0, 3, 2, 1], :]


@dataclass
class Observation:
    """The objects of one version's observation, one row per (object, step) box."""

    step: np.ndarray  # (K,) int
    track: np.ndarray  # (K,) int index into tokens
    polygons: np.ndarray  # (K,) shapely polygons
    bounds: np.ndarray  # (K, 4) xmin, ymin, xmax, ymax
    centre: np.ndarray  # (K, 2)
    tokens: list[str]
    is_agent: np.ndarray  # (N,) bool: VEHICLE / PEDESTRIAN / BICYCLE
    stopped: np.ndarray  # (N,) bool: not an agent, or agent speed <= 0.05 at its first step


@dataclass
class CaseGeometry:
    init: np.ndarray  # (11,) initial ego state
    map_tree: STRtree
    map_ids: list[str]
    drivable: np.ndarray  # (P,) bool
    lane: np.ndarray  # (P,) bool
    route_lane: np.ndarray  # (P,) bool
    intersection: np.ndarray  # (P,) bool
    centerline: shapely.LineString
    objects: list[dict]  # the case's objects, turned into each version's Observation on first use
    red_lights: list[tuple[shapely.Polygon, frozenset[int]]]
    past: np.ndarray  # (K, 11) past human states for history comfort
    ref_states: np.ndarray  # (41, 11) simulated PDM reference
    human_states: np.ndarray  # (41, 11) simulated human trajectory
    memo: dict = field(default_factory=dict)  # per-version observations, results of the reference and the human

    def observation(self, version: str) -> Observation:
        if ("obs", version) not in self.memo:
            self.memo[("obs", version)] = _observation(self.objects, self.init, version)
        return self.memo[("obs", version)]


def build(case: dict) -> CaseGeometry:
    """Precompute everything of ``case`` (a valid ``p3-metric-case/1`` dict) that does not depend on a candidate."""
    init = sim.initial_state(case["ego"])
    polys = np.empty(len(case["map"]), dtype=object)  # rings of different lengths: one polygon at a time
    polys[:] = [shapely.polygons(np.asarray(m["polygon"], dtype=np.float64)) for m in case["map"]]
    layers = np.array([m["layer"] for m in case["map"]], dtype=object)
    ids = [m["id"] for m in case["map"]]
    route = set(case["route_lane_ids"])
    lane = np.isin(layers, LANE_LAYERS)
    xy = np.asarray(case["centerline"], dtype=np.float64)[:, :2]
    # same line without repeated consecutive points (GEOS warns on their zero-length segments; values unchanged)
    xy = xy[np.concatenate([[True], np.any(np.diff(xy, axis=0) != 0, axis=1)])]
    centerline = shapely.linestrings(xy if len(xy) > 1 else np.repeat(xy, 2, axis=0))
    shapely.prepare(centerline)

    connector = {m["id"]: p for m, p in zip(case["map"], polys, strict=True) if m["layer"] == "LANE_CONNECTOR"}
    red = [
        (connector[r["lane_connector_id"]], frozenset(r["steps"]))
        for r in case["red_lights"]
        if r["lane_connector_id"] in route and r["lane_connector_id"] in connector  # navsim: on-route connectors
    ]
    ref_and_human = np.array([case["pdm_reference"], case["human_trajectory"]], dtype=np.float64)
    states = sim.simulate_poses(init, ref_and_human)
    return CaseGeometry(
        init=init,
        map_tree=STRtree(polys),
        map_ids=ids,
        drivable=np.isin(layers, DRIVABLE_LAYERS),
        lane=lane,
        route_lane=lane & np.array([i in route for i in ids], dtype=bool),
        intersection=layers == "INTERSECTION",
        centerline=centerline,
        objects=case["objects"],
        red_lights=red,
        past=sim.interpolate_past(np.asarray(case["past_human"], dtype=np.float64)),
        ref_states=states[0],
        human_states=states[1],
    )


def _observation(objects: list[dict], init: np.ndarray, version: str) -> Observation:
    last = OBS_LAST_STEP[version]
    if version == "v2":
        # navsim v2 non-reactive traffic: tracks whose box overlaps the initial ego box at t0 are removed
        c, s = np.cos(init[sim.H]), np.sin(init[sim.H])
        ego = shapely.polygons(
            box_corners(
                init[0] + sim.REAR_AXLE_TO_CENTER * c,
                init[1] + sim.REAR_AXLE_TO_CENTER * s,
                init[2],
                sim.LENGTH,
                sim.WIDTH,
            )
        )
        at_t0 = [o for o in objects if o["states"][0][0] == 0]
        if at_t0:
            first = np.array([o["states"][0] for o in at_t0], dtype=np.float64)
            dims = np.array([[o["length"], o["width"]] for o in at_t0], dtype=np.float64)
            boxes = shapely.polygons(box_corners(first[:, 1], first[:, 2], first[:, 3], dims[:, 0], dims[:, 1]))
            removed = {o["track_token"] for o, hit in zip(at_t0, shapely.intersects(boxes, ego), strict=True) if hit}
        else:
            removed = set()
        keep = [o for o in objects if o["track_token"] not in removed]
        objects = keep
    rows, tracks, dims = [], [], []
    tokens, is_agent, stopped = [], [], []
    for o in objects:
        st = np.asarray(o["states"], dtype=np.float64)
        st = st[st[:, 0] <= last]
        if len(st) == 0:
            continue
        n = len(tokens)
        tokens.append(o["track_token"])
        agent = o["type"] in AGENT_TYPES
        is_agent.append(agent)
        stopped.append(not agent or float(np.hypot(st[0, 4], st[0, 5])) <= STOPPED_TRACK_SPEED)
        rows.append(st)
        tracks.append(np.full(len(st), n))
        dims.append(np.tile([o["length"], o["width"]], (len(st), 1)))
    if rows:
        st, track, dim = np.concatenate(rows), np.concatenate(tracks), np.concatenate(dims)
    else:
        st, track, dim = np.zeros((0, 6)), np.zeros(0, dtype=int), np.zeros((0, 2))
    corners = box_corners(st[:, 1], st[:, 2], st[:, 3], dim[:, 0], dim[:, 1])
    polygons = shapely.polygons(corners) if len(st) else np.zeros(0, dtype=object)
    bounds = np.concatenate([corners.min(axis=1), corners.max(axis=1)], axis=1) if len(st) else np.zeros((0, 4))
    return Observation(
        step=st[:, 0].astype(int),
        track=track.astype(int),
        polygons=polygons,
        bounds=bounds,
        centre=st[:, 1:3],
        tokens=tokens,
        is_agent=np.array(is_agent, dtype=bool),
        stopped=np.array(stopped, dtype=bool),
    )


def ego_coords(states: np.ndarray) -> np.ndarray:
    """(B, T, 11) rear-axle states -> (B, T, 5, 2) footprint FL, RL, RR, FR and centre (navsim translate order)."""
    h = states[..., sim.H]
    c, s = np.cos(h)[..., None], np.sin(h)[..., None]
    cx = states[..., sim.X][..., None] + sim.REAR_AXLE_TO_CENTER * c
    cy = states[..., sim.Y][..., None] + sim.REAR_AXLE_TO_CENTER * s
    half_pi = np.pi / 2.0
    hh = h[..., None]
    x = cx + (_LAT * np.cos(hh + half_pi) + _LON * np.cos(hh))
    y = cy + (_LAT * np.sin(hh + half_pi) + _LON * np.sin(hh))
    return np.stack([x, y], axis=-1)


def footprints(coords: np.ndarray) -> np.ndarray:
    """(..., 5, 2) footprint coords -> shapely polygons FL, RL, RR, FR, FL (exterior starts at the front left).

    Non-finite or absurd coordinates (beyond ``MAX_COORD_M`` of the origin: GEOS fails on them) are refused with a
    ValueError naming the reason.
    """
    if not np.isfinite(coords).all():
        raise ValueError("ego footprint: non-finite coordinates")
    if np.abs(coords).max(initial=0.0) > MAX_COORD_M:
        raise ValueError(f"ego footprint: |coordinate| above {MAX_COORD_M:g} m")
    ring = coords.copy()
    ring[..., 4, :] = ring[..., 0, :]
    return shapely.polygons(ring)


@dataclass
class EgoAreas:
    multiple_lanes: np.ndarray  # (B, T) bool
    non_drivable: np.ndarray  # (B, T) bool
    oncoming: np.ndarray  # (B, T) bool
    centre_in_intersection: np.ndarray  # (B, T) bool
    rear_axle_in_intersection: np.ndarray  # (B, T) bool


def ego_areas(geom: CaseGeometry, states: np.ndarray, coords: np.ndarray) -> EgoAreas:
    """Map-area flags of each state (navsim ``_calculate_ego_area`` and ``is_in_layer``; strict containment)."""
    b, t = coords.shape[:2]
    pts = np.concatenate([coords, states[..., None, :2]], axis=2)  # (B, T, 6, 2): 4 corners, centre, rear axle
    flat = pts.reshape(-1, 2)
    n_poly = len(geom.map_ids)
    inside = np.zeros((len(flat), n_poly), dtype=bool)
    pt_idx, poly_idx = geom.map_tree.query(shapely.points(flat), predicate="within")
    inside[pt_idx, poly_idx] = True
    inside = inside.reshape(b, t, 6, n_poly)
    corners = inside[:, :, :4]
    lane_counts = corners[..., geom.lane].sum(axis=2)  # (B, T, lanes): corners inside each lane polygon
    multiple = ((lane_counts > 0).sum(axis=-1) > 1) & np.all(lane_counts != 4, axis=-1)
    non_drivable = corners[..., geom.drivable].any(axis=-1).sum(axis=-1) < 4
    oncoming = ~inside[:, :, 4][..., geom.route_lane].any(axis=-1)
    return EgoAreas(
        multiple_lanes=multiple,
        non_drivable=non_drivable,
        oncoming=oncoming,
        centre_in_intersection=inside[:, :, 4][..., geom.intersection].any(axis=-1),
        rear_axle_in_intersection=inside[:, :, 5][..., geom.intersection].any(axis=-1),
    )


def intersecting_pairs(
    ego_polys: np.ndarray, ego_bounds: np.ndarray, ego_idx: np.ndarray, obs: Observation, obj_idx: np.ndarray
) -> np.ndarray:
    """Mask of the candidate pairs (ego polygon ego_idx[i], object box obj_idx[i]) that intersect.

    ``ego_polys``/``ego_bounds`` are flat; a bounding-box test runs first, shapely only on the survivors.
    """
    eb, ob = ego_bounds[ego_idx], obs.bounds[obj_idx]
    cand = (eb[:, 0] <= ob[:, 2]) & (ob[:, 0] <= eb[:, 2]) & (eb[:, 1] <= ob[:, 3]) & (ob[:, 1] <= eb[:, 3])
    hit = np.zeros(len(ego_idx), dtype=bool)
    if cand.any():
        hit[cand] = shapely.intersects(ego_polys[ego_idx[cand]], obs.polygons[obj_idx[cand]])
    return hit
