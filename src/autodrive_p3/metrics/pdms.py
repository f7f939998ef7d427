"""NAVSIM PDM score: v1 PDMS (navsim v1.1, the leaderboard one) and v2 EPDMS (navsim main, one-stage navtest).

Re-implemented from docs/metrics.md §2 (facts read from navsim and nuplan-devkit; no code copied)::

    v1  score = NC * DAC * (5 EP + 5 TTC + 2 C) / 12                  (DDC reported, weight 0)
    v2  score = NC * DAC * DDC * TLC * (5 EP + 5 TTC + 2 LK + 2 HC [+ 2 EC]) / (14 [16])

``score(case, poses)`` scores ONE candidate trajectory against the case's PDM-Closed reference proposal (EP is
normalised by the better of the two, as in navsim: never batch candidates together for EP). ``score_many`` scores
several candidates of one case (GRPO rollouts) with one batched simulation, each still against the reference
alone. Per-case geometry (map tree, observation boxes, simulated reference and human) is built once and cached,
so scoring many trajectories of one case pays for it once (the cache is keyed by the case object: treat a case
as read-only once scored, or pass a new dict). ``score_dataset`` adds v2's two-frame extended comfort
(EC) between consecutive frames of a log and ``aggregate`` gives the dataset means.

Candidate poses: float (8, 3) [x, y, heading], x forward, y left, relative to the rear axle at t0, 0.5 s apart.

Cross-checked against the real navsim scorer (v1.1 and main, every sub-metric, the human filter and EC equal on
2,201 trajectories): docs/pdms.md, ``benchmarks/crosscheck_pdms.py``.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from typing import Literal

import numpy as np
import shapely

from autodrive_p3.metrics import navsim_geometry as ng
from autodrive_p3.metrics import navsim_sim as sim
from autodrive_p3.metrics.metric_case import validate_case
from autodrive_p3.metrics.navsim_comfort import comfort_v1, extended_comfort, history_comfort

Version = Literal["v1", "v2"]
KEYS = {
    "v1": ("nc", "dac", "ddc", "ep", "ttc", "comfort", "score"),
    "v2": ("nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc", "score"),
}
WEIGHTS = {"v1": {"ep": 5.0, "ttc": 5.0, "comfort": 2.0}, "v2": {"ep": 5.0, "ttc": 5.0, "lk": 2.0, "hc": 2.0}}
EC_WEIGHT = 2.0
MULTIPLICATIVE = {"v1": ("nc", "dac"), "v2": ("nc", "dac", "ddc", "tlc")}
HUMAN_FILTERED = ("nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc")  # navsim v2 PDMResults columns

PROGRESS_THRESHOLD = 5.0  # [m] below this best progress, EP = 1
STOPPED_EGO_SPEED = 5e-2  # collision classification
TTC_STOPPED_SPEED = 5e-3  # TTC ignores an ego slower than this
DDC_WINDOW = 10  # 1 s at 0.1 s
DDC_COMPLIANCE, DDC_VIOLATION = 2.0, 6.0  # [m]
LK_DEVIATION, LK_STEPS = 0.5, math.ceil(2.0 / sim.DT)  # [m], 20 consecutive steps
AHEAD, BEHIND = np.deg2rad(30.0), np.deg2rad(150.0)
MAX_EC_GAP = 0.55  # [s] navsim infer_start_adjacent_mapping

_CACHE: OrderedDict[int, tuple[dict, ng.CaseGeometry]] = OrderedDict()
_CACHE_SIZE = 64


def geometry(case: dict) -> ng.CaseGeometry:
    """The cached per-case geometry (validated and built on first use; keyed by the case object)."""
    hit = _CACHE.get(id(case))
    if hit is not None and hit[0] is case:
        _CACHE.move_to_end(id(case))
        return hit[1]
    geom = ng.build(validate_case(case))
    _CACHE[id(case)] = (case, geom)  # the entry holds the case, so its id cannot be reused while cached
    if len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return geom


def _angle(ego: np.ndarray, point: np.ndarray) -> float:
    """nuPlan get_agent_relative_angle: angle between the ego heading and the vector to ``point`` (NaN if 0)."""
    vx, vy = point[0] - ego[0], point[1] - ego[1]
    norm = math.hypot(vx, vy)
    if norm == 0.0:
        return math.nan
    d = math.cos(ego[2]) * (vx / norm) + math.sin(ego[2]) * (vy / norm)
    return math.acos(d) if -1.0 <= d <= 1.0 else math.nan


def _submetrics(geom: ng.CaseGeometry, states: np.ndarray, version: Version, with_history: bool) -> dict:
    """Per-proposal sub-metrics (arrays (B,)) of simulated states (B, 41, 11), before EP normalisation."""
    b, t = states.shape[:2]
    coords = ng.ego_coords(states)
    areas = ng.ego_areas(geom, states, coords)
    polys = ng.footprints(coords)  # (B, T)
    flat_polys = polys.reshape(-1)
    bounds = np.concatenate([coords[..., :4, :].min(axis=2), coords[..., :4, :].max(axis=2)], axis=-1).reshape(-1, 4)
    obs = geom.observation(version)
    speed = np.hypot(states[..., sim.VX], states[..., sim.VY])
    risky = areas.multiple_lanes | areas.non_drivable
    out: dict[str, np.ndarray] = {}

    # NC: at-fault collisions against the observation at each step (objects only where listed)
    nc = np.ones(b)
    valid = obs.step < t
    k_idx = np.nonzero(valid)[0]
    if len(k_idx):
        pb = np.repeat(np.arange(b), len(k_idx))
        pk = np.tile(k_idx, b)
        ego_i = pb * t + obs.step[pk]
        hit = ng.intersecting_pairs(flat_polys, bounds, ego_i, obs, pk)
        order = np.lexsort((pk[hit], obs.step[pk[hit]], pb[hit]))
        ignored: list[set[int]] = [set() for _ in range(b)]
        for p, k in zip(pb[hit][order].tolist(), pk[hit][order].tolist(), strict=True):
            track, step = obs.track[k], obs.step[k]
            if track in ignored[p]:
                continue
            if speed[p, step] <= STOPPED_EGO_SPEED:  # stopped ego: never at fault
                at_fault = False
            elif obs.stopped[track]:  # stopped track (or static object)
                at_fault = True
            elif _angle(states[p, step, :3], obs.centre[k]) > BEHIND:  # rear collision
                at_fault = False
            elif shapely.intersects(shapely.linestrings(coords[p, step, [0, 3]]), obs.polygons[k]):  # front bumper
                at_fault = True
            else:  # lateral: at fault only when ego straddles lanes or leaves the drivable area
                at_fault = bool(risky[p, step])
            if at_fault:
                nc[p] = min(nc[p], 0.0 if obs.is_agent[track] else 0.5)
            else:
                ignored[p].add(track)
    out["nc"] = nc

    out["dac"] = (~areas.non_drivable.any(axis=1)).astype(np.float64)

    # DDC: distance driven against traffic (centre off the on-route lanes) within any 1 s window
    centre = coords[:, :, 4]
    step_len = np.zeros((b, t))
    step_len[:, 1:] = np.linalg.norm(np.diff(centre, axis=1), axis=-1)
    mask = areas.oncoming if version == "v1" else areas.oncoming & ~areas.centre_in_intersection
    onc = np.where(mask, step_len, 0.0)
    csum = np.concatenate([np.zeros((b, 1)), np.cumsum(onc, axis=1)], axis=1)
    lo = np.maximum(0, np.arange(t) - DDC_WINDOW)
    worst = (csum[:, 1:] - csum[:, lo]).max(axis=1)
    out["ddc"] = np.where(worst < DDC_COMPLIANCE, 1.0, np.where(worst < DDC_VIOLATION, 0.5, 0.0))

    if version == "v2":  # TLC: the footprint touches a red on-route lane connector
        tlc = np.ones(b)
        for poly, steps in geom.red_lights:
            idx = sorted(s for s in steps if s < t)
            if idx:
                tlc[shapely.intersects(polys[:, idx], poly).any(axis=1)] = 0.0
        out["tlc"] = tlc

    # raw progress along the centreline (clipped at 0)
    proj = shapely.line_locate_point(geom.centerline, shapely.points(centre[:, [0, -1]]))
    out["progress"] = np.maximum(proj[:, 1] - proj[:, 0], 0.0)

    out["ttc"] = _ttc(geom, states, coords, areas, speed, obs, version)

    if version == "v1":
        out["comfort"] = comfort_v1(states)
    else:
        # LK: 2 s in a row more than 0.5 m off the centreline (intersection steps neither count nor reset)
        dev = shapely.distance(shapely.points(centre), geom.centerline)
        lk = np.ones(b)
        for p in range(b):
            run = 0
            for step in range(t):
                if areas.centre_in_intersection[p, step]:
                    continue
                run = run + 1 if dev[p, step] > LK_DEVIATION else 0
                if run >= LK_STEPS:
                    lk[p] = 0.0
                    break
        out["lk"] = lk
        out["hc"] = history_comfort(geom.past, states) if with_history else np.ones(b)
    return out


def _ttc(geom, states, coords, areas, speed, obs: ng.Observation, version: Version) -> np.ndarray:
    """TTC within bound: the footprint projected 0/0.3/0.6/0.9 s ahead at constant velocity meets a track."""
    b, t = states.shape[:2]
    ttc = np.ones(b)
    n_eval = t if version == "v1" else t - max(ng.TTC_OFFSETS)  # v1: 0..40 (51-frame observation); v2: 0..31
    h = states[..., sim.H]
    dxy = np.stack([np.cos(h) * speed, np.sin(h) * speed], axis=-1)  # (B, T, 2)
    # candidate (object box k at step s) <-> (time i = s - d, offset d)
    ks, ds, ts = [], [], []
    for di, d in enumerate(ng.TTC_OFFSETS):
        i = obs.step - d
        ok = (i >= 0) & (i < n_eval)
        ks.append(np.nonzero(ok)[0])
        ds.append(np.full(ok.sum(), di))
        ts.append(i[ok])
    k_all, d_all, t_all = np.concatenate(ks), np.concatenate(ds), np.concatenate(ts)
    if not len(k_all):
        return ttc
    offsets = np.array(ng.TTC_OFFSETS, dtype=np.float64) * sim.DT
    ring = coords[:, :n_eval, None, :, :] + dxy[:, :n_eval, None, None, :] * offsets[None, None, :, None, None]
    ring[..., 4, :] = ring[..., 0, :]
    polys = shapely.polygons(ring).reshape(-1)  # (B * n_eval * 4)
    corners = ring[..., :4, :]
    bounds = np.concatenate([corners.min(axis=-2), corners.max(axis=-2)], axis=-1).reshape(-1, 4)
    n_off = len(ng.TTC_OFFSETS)
    pb = np.repeat(np.arange(b), len(k_all))
    pk, pd, pt = np.tile(k_all, b), np.tile(d_all, b), np.tile(t_all, b)
    hit = ng.intersecting_pairs(polys, bounds, (pb * n_eval + pt) * n_off + pd, obs, pk)
    pb, pk, pd, pt = pb[hit], pk[hit], pd[hit], pt[hit]
    order = np.lexsort((pk, pd, pt, pb))
    ignored: list[set[int]] = [set() for _ in range(b)]
    for p, k, i in zip(pb[order].tolist(), pk[order].tolist(), pt[order].tolist(), strict=True):
        track = obs.track[k]
        if ttc[p] == 0.0 or track in ignored[p] or speed[p, i] < TTC_STOPPED_SPEED:
            continue
        angle = _angle(states[p, i, :3], obs.centre[k])
        risky = areas.multiple_lanes[p, i] or areas.non_drivable[p, i] or areas.rear_axle_in_intersection[p, i]
        if angle < AHEAD or (risky and not angle > BEHIND):
            ttc[p] = 0.0
        else:
            ignored[p].add(track)
    return ttc


def _finalise(sub: dict, ref: dict, p: int, version: Version) -> dict:
    """Sub-scores of proposal p with EP normalised against the reference proposal; the score without EC."""
    mult = float(np.prod([sub[k][p] for k in MULTIPLICATIVE[version]]))
    ref_mult = float(np.prod([ref[k] for k in MULTIPLICATIVE[version]]))
    raw = float(sub["progress"][p])
    best = max(raw * mult, ref["progress"] * ref_mult)
    if version == "v1":  # v1.1: masked progress; EP 0 for a failing proposal under the 5 m threshold
        ep = raw * mult / best if best > PROGRESS_THRESHOLD else (0.0 if mult == 0.0 else 1.0)
    else:  # v2: unmasked progress, clipped
        ep = min(max(raw / best, 0.0), 1.0) if best > PROGRESS_THRESHOLD else 1.0
    row = {k: float(sub[k][p]) for k in KEYS[version] if k not in ("ep", "score")}
    row["ep"] = ep
    row["score"] = _combine(row, version)
    return {k: row[k] for k in KEYS[version]}


def _combine(row: dict, version: Version, ec: float | None = None) -> float:
    mult = float(np.prod([row[k] for k in MULTIPLICATIVE[version]]))
    weights = dict(WEIGHTS[version])
    values = {k: row[k] for k in weights}
    if ec is not None and not math.isnan(ec):
        weights["ec"], values["ec"] = EC_WEIGHT, ec
    return mult * sum(weights[k] * values[k] for k in weights) / sum(weights.values())


def _reference(geom: ng.CaseGeometry, version: Version) -> dict:
    """Multiplicative metrics and raw progress of the PDM reference proposal (cached per version)."""
    key = ("ref", version)
    if key not in geom.memo:
        sub = _submetrics(geom, geom.ref_states[None], version, with_history=False)
        geom.memo[key] = {k: float(sub[k][0]) for k in (*MULTIPLICATIVE[version], "progress")}
    return geom.memo[key]


def _human(geom: ng.CaseGeometry) -> dict:
    """The logged human trajectory scored alone (v2; no past -> HC 1; single proposal -> EP 1), cached."""
    if "human" not in geom.memo:
        sub = _submetrics(geom, geom.human_states[None], "v2", with_history=False)
        alone = {k: float(v[0]) for k, v in sub.items()}
        geom.memo["human"] = _finalise(sub, alone, 0, "v2")
    return geom.memo["human"]


def score_batch(case: dict, poses: np.ndarray, version: Version, human_penalty_filter: bool = False):
    """Rows of ``score_many`` and the (N, 41, 11) simulated states (for extended comfort)."""
    if version not in KEYS:
        raise ValueError(f"version must be 'v1' or 'v2', got {version!r}")
    if human_penalty_filter and version != "v2":
        raise ValueError("human_penalty_filter exists in navsim v2 only (use version='v2')")
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (8, 3):
        raise ValueError(f"poses must be float (8, 3) [x, y, heading] per trajectory, got {poses.shape}")
    # Model output never raises: a non-finite or absurd trajectory scores 0 on every sub-metric, with its reason
    # in the row's "rejected" key; the others are scored as a batch without it.
    problems = [sim.pose_problem(p) for p in poses]
    ok = [i for i, why in enumerate(problems) if why is None]
    geom = geometry(case)
    states = np.full((len(poses), sim.NUM_STEPS + 1, 11), np.nan)
    rows: list[dict] = [{**{k: 0.0 for k in KEYS[version]}, "rejected": why} for why in problems]
    if ok:
        states[ok] = sim.simulate_poses(geom.init, poses[ok])
        sub = _submetrics(geom, states[ok], version, with_history=True)
        ref = _reference(geom, version)
        for j, i in enumerate(ok):
            rows[i] = _finalise(sub, ref, j, version)
    if human_penalty_filter and case.get("scene_type", "ORIGINAL") == "ORIGINAL":
        human = _human(geom)
        failed = [k for k in HUMAN_FILTERED if human[k] == 0.0]
        if failed:
            for row in (rows[i] for i in ok):
                row.update({k: 1.0 for k in failed})
                row["score"] = _combine(row, version)
    return rows, states


def score(case: dict, poses, version: Version = "v1", human_penalty_filter: bool = False) -> dict:
    """Score one trajectory (8, 3) on one metric case; keys ``KEYS[version]`` (v2 score without EC).

    >>> from autodrive_p3.metrics.navsim_sim import POSE_DT
    >>> import numpy as np
    >>> case = {"schema": "p3-metric-case/1", "token": "t", "ego": dict(x=0.0, y=0.0, heading=0.0, vx=5.0, vy=0.0,
    ...     ax=0.0, ay=0.0, tire_angle=0.0), "map": [{"id": "RB", "layer": "ROADBLOCK", "polygon": [[-50, -4],
    ...     [100, -4], [100, 4], [-50, 4]]}, {"id": "L", "layer": "LANE", "polygon": [[-50, -4], [100, -4],
    ...     [100, 4], [-50, 4]]}], "route_lane_ids": ["L"], "centerline": [[-50, 0, 0], [100, 0, 0]],
    ...     "objects": [], "red_lights": [], "pdm_reference": [[5 * POSE_DT * k, 0, 0] for k in range(1, 9)],
    ...     "human_trajectory": [[5 * POSE_DT * k, 0, 0] for k in range(1, 9)],
    ...     "past_human": [[t, 5 * t, 0, 0, 5, 0, 0, 0] for t in (-1.5, -1.0, -0.5, 0.0)]}
    >>> score(case, case["pdm_reference"], "v2")
    {'nc': 1.0, 'dac': 1.0, 'ddc': 1.0, 'tlc': 1.0, 'ep': 1.0, 'ttc': 1.0, 'lk': 1.0, 'hc': 1.0, 'score': 1.0}
    """
    return score_batch(case, np.asarray(poses, dtype=np.float64)[None], version, human_penalty_filter)[0][0]


def score_many(case: dict, poses: Sequence, version: Version = "v1", human_penalty_filter: bool = False) -> list:
    """Score several trajectories (N, 8, 3) of one case, each against the reference alone (= N ``score`` calls)."""
    return score_batch(case, poses, version, human_penalty_filter)[0]


def simulated_states(case: dict, poses) -> np.ndarray:
    """The (41, 11) simulated ego states of a trajectory (global frame, rear axle), as navsim's scorer sees them."""
    return sim.simulate_poses(geometry(case).init, np.asarray(poses, dtype=np.float64)[None])[0]


def score_dataset(
    cases: Iterable[dict], poses: dict[str, object], version: Version = "v2", human_penalty_filter: bool = False
) -> list[dict]:
    """Score one trajectory per case token (``poses[token]``); v2 adds EC for consecutive frames of a log.

    Frames are consecutive when both are ORIGINAL, share ``log_name`` and their ``timestamp``s are within 0.55 s
    (navsim's one-stage mapping). Each row: ``token``, the version's keys, and for v2 ``ec`` (NaN without a
    previous frame) with ``score`` then including EC (weight dropped when NaN), which is what navsim averages.
    """
    cases = list(cases)
    rows, states = [], {}
    for case in cases:
        token = case["token"]
        scored, st = score_batch(case, np.asarray(poses[token], dtype=np.float64)[None], version, human_penalty_filter)
        rows.append({"token": token, **scored[0]})
        states[token] = st[0]
    if version == "v2":
        add_extended_comfort(rows, states, previous_frames(cases))
    return rows


def previous_frames(cases: Iterable[dict]) -> dict[str, tuple[str, float]]:
    """token -> (previous token, dt s) for ORIGINAL frames of one ``log_name`` whose ``timestamp``s are <= 0.55 s
    apart (navsim ``infer_start_adjacent_mapping``); cases without log_name/timestamp have no previous frame."""
    groups: dict[str, list[tuple[float, str]]] = {}
    for case in cases:
        if "log_name" in case and "timestamp" in case and case.get("scene_type", "ORIGINAL") == "ORIGINAL":
            groups.setdefault(case["log_name"], []).append((float(case["timestamp"]), case["token"]))
    previous = {}
    for frames in groups.values():
        frames.sort()
        for (t0, prev), (t1, cur) in zip(frames[:-1], frames[1:], strict=True):
            if abs(t1 - t0) <= MAX_EC_GAP:
                previous[cur] = (prev, t1 - t0)
    return previous


def add_extended_comfort(rows: list[dict], states: dict[str, np.ndarray], previous: dict) -> None:
    """Set ``ec`` (NaN without a scored previous frame) on v2 rows and fold it into ``score`` (weight 2 of 16)."""
    for row in rows:
        pair = previous.get(row["token"])
        ok = pair is not None and pair[0] in states
        ok = ok and np.isfinite(states[row["token"]]).all() and np.isfinite(states[pair[0]]).all()  # not rejected
        row["ec"] = extended_comfort(states[row["token"]], states[pair[0]], pair[1]) if ok else math.nan
        row["score"] = _combine(row, "v2", row["ec"])


def aggregate(rows: Sequence[dict]) -> dict[str, float]:
    """Dataset means over tokens of every numeric column (NaN-skipping; ``ec`` over the frames that have one)."""
    keys = [k for k in rows[0] if k not in ("token", "rejected")] if rows else []
    out = {}
    for k in keys:
        vals = np.array([r[k] for r in rows], dtype=np.float64)
        out[k] = float(np.nanmean(vals)) if np.isfinite(vals).any() else math.nan
    out["n"] = float(len(rows))
    out["n_rejected"] = float(sum("rejected" in r for r in rows))
    return out
