"""Traffic participants and their behaviour: lane following with IDM, stopping at lights and behind obstacles.

Every actor moves along its own :class:`~autodrive_p3.world.roads.Polyline` (a lane route, a shoulder, a crosswalk).
Vehicles (the ego included) choose a longitudinal acceleration with the Intelligent Driver Model against the most
restrictive of: the desired speed (speed limit, slowed for curvature), every actor ahead in their corridor (a
leader moving along the path, or a crossing / oncoming actor predicted to enter the corridor within a few
seconds, which counts as a stopped obstacle), and the stop line of a red (or stoppable yellow) light.
Pedestrians walk at a constant speed once their start time has come; parked and broken-down vehicles stand still.

Example:
    >>> round(idm_accel(v=10.0, v0=10.0, gap=1e9, dv=0.0), 6)
    0.0
    >>> idm_accel(v=10.0, v0=15.0, gap=5.0, dv=10.0) < -5
    True
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from autodrive_p3.world.roads import Polyline

# Class -> (length, width, height) means (m) and nuScenes category.
DIMENSIONS = {
    "car": (4.6, 1.9, 1.6),
    "bus": (11.5, 2.9, 3.4),
    "truck": (7.5, 2.6, 3.2),
    "bicycle": (1.8, 0.6, 1.7),
    "motorcycle": (2.1, 0.8, 1.5),
    "pedestrian": (0.6, 0.6, 1.75),
}
NUSCENES_CATEGORY = {
    "car": "vehicle.car",
    "bus": "vehicle.bus.rigid",
    "truck": "vehicle.truck",
    "bicycle": "vehicle.bicycle",
    "motorcycle": "vehicle.motorcycle",
    "pedestrian": "human.pedestrian.adult",
}

# A_LAT: lateral acceleration in curves (m/s^2); 2.0 took turns faster than NAVSIM's LQR tracker follows the path
A_MAX, B_COMF, B_MAX, TIME_GAP, S0, A_LAT = 1.5, 2.0, 7.0, 1.2, 2.5, 1.5
PREDICT_S = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0)


@dataclass
class Actor:
    """One participant. ``s``, ``v``, ``a`` along ``path``; the path point is the *reference point*.

    For agents the reference point is the box centre; for the ego it is the rear axle and the box centre lies
    ``centre_offset`` metres ahead of it.
    """

    id: str
    cls: str
    length: float
    width: float
    height: float
    path: Polyline
    s: float
    v: float
    v0: float
    behaviour: str = "drive"  # drive | walk | parked | stopped
    start_t: float = 0.0  # walk: when the pedestrian starts
    stop_lines: list[tuple[float, str]] = field(default_factory=list)  # (s of the line, light id)
    centre_offset: float = 0.0
    a: float = 0.0
    lat: float = 0.0  # fixed lateral offset from the path (left +), e.g. a bicycle near the kerb
    stop_t: float = math.inf  # drive: brake to a standstill from this time on
    go_t: float = 0.0  # drive: stand still until this time (a queue that moves off later)

    def pose(self) -> np.ndarray:
        """Box centre (x, y, yaw) in the global frame."""
        p = self.path.pose(self.s)
        c, s = math.cos(p[2]), math.sin(p[2])
        x = p[0] + self.centre_offset * c - self.lat * s
        return np.array([x, p[1] + self.centre_offset * s + self.lat * c, p[2]])

    def velocity(self) -> np.ndarray:
        yaw = self.path.pose(self.s)[2]
        return np.array([self.v * math.cos(yaw), self.v * math.sin(yaw)])

    def state(self) -> tuple[np.ndarray, tuple[float, float]]:
        """(box centre pose, global velocity) with one path lookup."""
        x, y, yaw = self.path.pose(self.s)
        c, s = math.cos(yaw), math.sin(yaw)
        pose = np.array([x + self.centre_offset * c - self.lat * s, y + self.centre_offset * s + self.lat * c, yaw])
        return pose, (self.v * c, self.v * s)


def idm_accel(v: float, v0: float, gap: float, dv: float) -> float:
    """IDM acceleration (m/s^2) at speed ``v`` with desired ``v0``, bumper gap ``gap`` (m), approach rate ``dv``."""
    free = 1.0 - (v / max(v0, 0.1)) ** 4
    if gap >= 1e8:
        return A_MAX * free
    s_star = S0 + max(0.0, v * TIME_GAP + v * dv / (2 * math.sqrt(A_MAX * B_COMF)))
    return A_MAX * (free - (s_star / max(gap, 0.1)) ** 2)


def curvature_speed(path: Polyline) -> np.ndarray:
    """float[N]: the highest speed at each path vertex that keeps lateral acceleration under ``A_LAT``."""
    k = np.abs(path.curvature(window=3.0))
    return np.sqrt(A_LAT / np.maximum(k, 1e-4))


def desired_speed(actor: Actor, vcurve: np.ndarray) -> float:
    """Speed now that lets the actor brake comfortably to every curvature limit in the next 60 m."""
    path = actor.path
    # The vertices with actor.s <= s <= actor.s + 60 (path.s increases): a slice, found by bisection.
    lo, hi = bisect.bisect_left(path._s_list, actor.s), bisect.bisect_right(path._s_list, actor.s + 60.0)
    if hi <= lo:
        return actor.v0
    dist = path.s[lo:hi] - actor.s
    return float(min(actor.v0, np.min(np.sqrt(vcurve[lo:hi] ** 2 + 2 * B_COMF * dist))))


def footprint_extent(length: float, width: float, rel_yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half extents (along, across) of a box seen from a path whose heading differs by ``rel_yaw``."""
    c, s = np.abs(np.cos(rel_yaw)), np.abs(np.sin(rel_yaw))
    return 0.5 * (length * c + width * s), 0.5 * (length * s + width * c)


@dataclass
class WorldState:
    """All actors at one instant: box centre poses float[N, 3], velocities float[N, 2], (length, width) float[N, 2],
    and ``future`` float[N, len(PREDICT_S), 2]: where each actor will be over the next 3 s."""

    poses: np.ndarray
    vels: np.ndarray
    dims: np.ndarray
    future: np.ndarray
    vru: np.ndarray | None = None  # bool[N]: pedestrians and cyclists (always yielded to)

    @classmethod
    def of(cls, actors: list[Actor]) -> WorldState:
        """The current state, with futures predicted along each actor's own path at its current speed (others
        know which lane a vehicle follows, as a map-based predictor would)."""
        return Fleet(actors).state()


class Fleet:
    """A fixed list of actors with their paths' vertices side by side: :meth:`state` predicts every actor at once.

    The same arithmetic as one actor at a time (each actor's path lookup, then the same numpy operations on each
    value), batched over actors: the world state was a quarter of the closed loop's time actor by actor.
    """

    def __init__(self, actors: list[Actor]) -> None:
        self.actors = actors
        self.dims = np.array([(a.length, a.width) for a in actors]).reshape(-1, 2)
        self.vru = np.array([a.cls in ("pedestrian", "bicycle") for a in actors], dtype=bool)
        paths = [a.path for a in actors]
        self.n = np.array([len(p.s) for p in paths])
        self.off = np.r_[0, np.cumsum(self.n)[:-1]].astype(int)
        self.xy = np.concatenate([p.xy for p in paths]) if paths else np.zeros((0, 2))
        self.s = np.concatenate([p.s for p in paths]) if paths else np.zeros(0)
        # (actor, arc length) keys in lexicographic order: one searchsorted finds every actor's segment exactly.
        self.keys = np.repeat(np.arange(len(paths)), self.n) + 1j * self.s
        self.lat = np.array([a.lat for a in actors])
        self.centre_offset = np.array([a.centre_offset for a in actors])

    def state(self) -> WorldState:
        actors = self.actors
        n = len(actors)
        rows = []
        for a in actors:  # Actor.state inlined (Python floats, the same operations): 1/3 of this function's time
            path, s_ = a.path, a.s
            knots, pts = path._s_list, path._xy_list
            i = min(max(bisect.bisect_right(knots, s_) - 1, 0), len(knots) - 2)
            (x0, y0), (x1, y1) = pts[i], pts[i + 1]
            t = (s_ - knots[i]) / (knots[i + 1] - knots[i])
            x, y, yaw = x0 + (x1 - x0) * t, y0 + (y1 - y0) * t, math.atan2(y1 - y0, x1 - x0)
            c, s = math.cos(yaw), math.sin(yaw)
            co, lat = a.centre_offset, a.lat
            rows.append((x + co * c - lat * s, y + co * s + lat * c, yaw, a.v * c, a.v * s))
        table = np.array(rows).reshape(-1, 5)
        poses, vels = table[:, :3].copy(), table[:, 3:].copy()
        ts = np.array(PREDICT_S)
        future = np.empty((n, len(ts), 2))
        sv = np.array([(a.s, a.v) for a in actors]).reshape(-1, 2)
        moving = sv[:, 1] >= 0.05
        future[~moving] = poses[~moving, None, :2]
        m = np.flatnonzero(moving)
        if len(m):
            s = sv[m, :1] + sv[m, 1:] * ts  # float[M, 7]: as a.s + a.v * ts, actor by actor
            pos = np.searchsorted(self.keys, m[:, None] + 1j * s, side="right")
            local = np.clip(pos - self.off[m, None] - 1, 0, self.n[m, None] - 2)
            g = self.off[m, None] + local
            t = (s - self.s[g]) / (self.s[g + 1] - self.s[g])
            p0, p1 = self.xy[g], self.xy[g + 1]
            xy = p0 + (p1 - p0) * t[..., None]
            yaw = np.arctan2(p1[..., 1] - p0[..., 1], p1[..., 0] - p0[..., 0])
            f = xy + np.stack([-np.sin(yaw), np.cos(yaw)], -1) * self.lat[m, None, None]
            f += np.stack([np.cos(yaw), np.sin(yaw)], -1) * self.centre_offset[m, None, None]
            future[m] = f
        return WorldState(poses, vels, self.dims.copy(), future, self.vru.copy())


def plan_accel(
    actor: Actor, me: int, world: WorldState, light_states: dict[str, str], vcurve: np.ndarray, others: bool = True
) -> float:
    """The reactive longitudinal decision of a driving actor (ego or agent), m/s^2.

    ``world`` holds every actor (``me`` is this actor's index, ignored); ``light_states`` maps light id ->
    green|yellow|red. ``others=False`` skips the other actors (far-away traffic nobody sees: a speed-up).
    """
    v0 = desired_speed(actor, vcurve)
    front = actor.s + actor.centre_offset + actor.length / 2
    acc = idm_accel(actor.v, v0, 1e9, 0.0)
    # Inside an intersection (past a stop line) an actor clears it: it no longer yields to crossing vehicles that
    # are not already in its way (this is what keeps two yielding vehicles from blocking each other forever).
    committed = any(2.0 < front - s_line < 30.0 for s_line, _ in actor.stop_lines)
    my_half_w = actor.width / 2 + 0.35
    hx, hy, hyaw = actor.path.pose_tuple(actor.s)
    window = (actor.s - 10.0, actor.s + 100.0)
    idx = np.zeros(0, dtype=int)
    if others:
        # Only what is ahead and not far to the side can matter (in the actor's heading frame).
        dx, dy = world.poses[:, 0] - hx, world.poses[:, 1] - hy
        c, s_ = math.cos(hyaw), math.sin(hyaw)
        fwd, side = c * dx + s_ * dy, -s_ * dx + c * dy
        near = (fwd > -2.0) & (fwd < 85.0) & (np.abs(side) < 8.0 + 0.5 * np.maximum(fwd, 0.0))
        near[me] = False
        idx = np.flatnonzero(near)
    if len(idx):
        # Stage 1: current positions only; keep what is in the corridor or could reach it within 3 s. Projecting
        # each point is independent of the others in the batch, so the predicted positions are projected only
        # for what is kept (a third of the near actors).
        m = len(PREDICT_S)
        s_now, d_now = actor.path.project(world.poses[idx, :2], window=window)
        rel = world.poses[idx, 2] - actor.path.heading(s_now)
        speed = np.hypot(world.vels[idx, 0], world.vels[idx, 1])
        along, across = footprint_extent(world.dims[idx, 0], world.dims[idx, 1], rel)
        reach = speed * np.maximum(np.abs(np.sin(rel)), 0.15) * PREDICT_S[-1]
        keep = np.abs(d_now) < my_half_w + across + reach + 0.3
        idx, rel, along, across, speed = idx[keep], rel[keep], along[keep], across[keep], speed[keep]
    if len(idx):
        s, d = actor.path.project(world.future[idx].reshape(-1, 2), window=window)
        s, d = s.reshape(-1, m), d.reshape(-1, m)
        # Stage 2: the predicted positions of those.
        n = len(idx)
        in_corr = np.abs(d) < (my_half_w + across)[:, None]
        speed_along = speed * np.cos(rel)
        # Python floats for the per-actor loop (numpy scalars cost more than the arithmetic; the same values).
        s0, along_l, in_corr0 = s[:, 0].tolist(), along.tolist(), in_corr[:, 0].tolist()
        aligned, speed_along = (np.cos(rel) > 0.7).tolist(), speed_along.tolist()
        ahead_of = actor.s + actor.centre_offset
        for j in range(n):
            gap = s0[j] - along_l[j] - front
            if s0[j] <= ahead_of or gap > 80.0:
                continue
            if aligned[j]:
                if not in_corr0[j]:
                    continue
                dv = actor.v - max(0.0, speed_along[j])
            else:
                # Crossing or oncoming: a stopped obstacle if it is (or will be within 3 s) in my corridor ahead.
                hit = in_corr[j] & (s[j] - along_l[j] > front - 1.0)
                if committed and not (world.vru is not None and world.vru[idx[j]]):
                    hit[1:] = False
                if not hit.any():
                    continue
                gap = float(np.min(s[j][hit] - along_l[j])) - front
                dv = actor.v
            acc = min(acc, idm_accel(actor.v, v0, gap, dv))
    return _stop_lines_and_bounds(actor, v0, front, light_states, acc)


def _stop_lines_and_bounds(actor: Actor, v0: float, front: float, light_states: dict[str, str], acc: float) -> float:
    """``acc`` lowered for the red (or too-late yellow) stop lines ahead of ``actor``, then bounded to
    [-B_MAX, A_MAX]: the last rule of a decision, shared by :func:`plan_accel` and :func:`plan_accels`."""
    for s_line, light in actor.stop_lines:
        gap = s_line - front
        if gap < -0.5 or gap > 80.0:
            continue
        state = light_states.get(light, "green")
        if state == "red" or (state == "yellow" and gap > actor.v**2 / (2 * 3.0)):
            acc = min(acc, idm_accel(actor.v, v0, gap + S0 - 0.5, actor.v))
    return float(min(max(acc, -B_MAX), A_MAX))  # np.clip's value on a float, without its per-call cost


Job = tuple[Actor, int, WorldState, dict[str, str], np.ndarray, bool]


def plan_accels(jobs: list[Job]) -> list[float]:
    """:func:`plan_accel` of every ``(actor, me, world, light_states, vcurve, others)`` job, batched: the same
    arithmetic on each value as job by job (the same floats), with one set of numpy calls for all the jobs of a step
    instead of one per actor (the per-call cost of numpy on a few elements was most of the decision's time).

    Jobs sharing a world (the agents of one step) find their near actors together; every job's points are projected
    on its own path and window in one flat projection (:func:`_project_jobs`).
    """
    pre = []
    for actor, _, _, _, vcurve, _ in jobs:
        v0 = desired_speed(actor, vcurve)
        front = actor.s + actor.centre_offset + actor.length / 2
        # Inside an intersection (past a stop line) an actor clears it: it no longer yields to crossing vehicles
        # that are not already in its way (this keeps two yielding vehicles from blocking each other forever).
        committed = any(2.0 < front - s_line < 30.0 for s_line, _ in actor.stop_lines)
        pre.append((v0, front, committed, actor.width / 2 + 0.35, actor.path.pose_tuple(actor.s)))
    # Only what is ahead and not far to the side can matter (in each actor's heading frame): every job against the
    # actors of its world at once, float[A, N] (the distinct worlds side by side, N rows in all).
    active = [q for q, job in enumerate(jobs) if job[5]]
    worlds: dict[int, tuple[int, WorldState]] = {}
    for q in active:
        if id(jobs[q][2]) not in worlds:
            worlds[id(jobs[q][2])] = (sum(len(w.poses) for _, w in worlds.values()), jobs[q][2])
    ws = [w for _, w in worlds.values()]
    if len(ws) == 1:
        w_poses, w_vels, w_dims, w_future = ws[0].poses, ws[0].vels, ws[0].dims, ws[0].future
    elif ws:
        w_poses, w_vels, w_dims, w_future = (np.concatenate([getattr(w, f) for w in ws])
                                             for f in ("poses", "vels", "dims", "future"))  # fmt: skip
    live, counts, cols = [], [], np.zeros(0, int)
    if active:
        hx = np.array([pre[q][4][0] for q in active])[:, None]
        hy = np.array([pre[q][4][1] for q in active])[:, None]
        c = np.array([math.cos(pre[q][4][2]) for q in active])[:, None]
        s_ = np.array([math.sin(pre[q][4][2]) for q in active])[:, None]
        dx, dy = w_poses[None, :, 0] - hx, w_poses[None, :, 1] - hy
        fwd, side = c * dx + s_ * dy, -s_ * dx + c * dy
        near = (fwd > -2.0) & (fwd < 85.0) & (np.abs(side) < 8.0 + 0.5 * np.maximum(fwd, 0.0))
        off = np.array([worlds[id(jobs[q][2])][0] for q in active])
        if len(ws) > 1:  # each job sees its own world only
            n = np.array([len(jobs[q][2].poses) for q in active])
            col = np.arange(len(w_poses))[None]
            near &= (col >= off[:, None]) & (col < (off + n)[:, None])
        near[np.arange(len(active)), off + [jobs[q][1] for q in active]] = False
        n_near = near.sum(1).tolist()
        cols = np.nonzero(near)[1]
        live = [q for q, n in zip(active, n_near, strict=True) if n]
        counts = [n for n in n_near if n]
    kept: dict[int, tuple] = {}
    if live:
        # Stage 1: current positions only; keep what is in the corridor or could reach it within 3 s.
        poses, vels, dims = w_poses[cols], w_vels[cols], w_dims[cols]
        paths = [(jobs[q][0].path, jobs[q][0].s) for q in live]
        s_now, d_now = _project_jobs(paths, counts, poses[:, :2])
        rel = poses[:, 2] - _heading_jobs([p for p, _ in paths], counts, s_now)
        speed = np.hypot(vels[:, 0], vels[:, 1])
        along, across = footprint_extent(dims[:, 0], dims[:, 1], rel)
        reach = speed * np.maximum(np.abs(np.sin(rel)), 0.15) * PREDICT_S[-1]
        half_w = np.repeat([pre[q][3] for q in live], counts)
        keep = np.abs(d_now) < half_w + across + reach + 0.3
        # Stage 2: the predicted positions of those (projected only for what stage 1 keeps).
        kcounts = np.add.reduceat(keep, np.cumsum(counts) - counts).tolist()
        if any(kcounts):
            w_vru = np.concatenate([w.vru if w.vru is not None else np.zeros(len(w.poses), bool) for w in ws])
            fut, vru = w_future[cols[keep]], w_vru[cols[keep]]
            k_live = [q for q, n in zip(live, kcounts, strict=True) if n]
            kc = [n for n in kcounts if n]
            m = len(PREDICT_S)
            s, d = _project_jobs([(jobs[q][0].path, jobs[q][0].s) for q in k_live], [m * n for n in kc],
                                 fut.reshape(-1, 2))  # fmt: skip
            s, d = s.reshape(-1, m), d.reshape(-1, m)
            rel, along, across, speed = rel[keep], along[keep], across[keep], speed[keep]
            in_corr = np.abs(d) < (half_w[keep] + across)[:, None]
            speed_along = speed * np.cos(rel)
            aligned = np.cos(rel) > 0.7
            lists = (s.tolist(), along.tolist(), in_corr.tolist(), aligned.tolist(), speed_along.tolist(),
                     vru.tolist())  # fmt: skip
            o = 0
            for q, n in zip(k_live, kc, strict=True):
                kept[q] = (n, o, lists)
                o += n
    out = []
    for q, (actor, _, _, light_states, _, _) in enumerate(jobs):
        v0, front, committed, _, _ = pre[q]
        acc = idm_accel(actor.v, v0, 1e9, 0.0)
        if q in kept:
            n, o, (s_l, along_l, in_corr_l, aligned_l, speed_along_l, vru_l) = kept[q]
            # Python floats for the per-actor loop (numpy scalars cost more than the arithmetic; the same values).
            ahead_of = actor.s + actor.centre_offset
            for j in range(o, o + n):
                s_j, al = s_l[j], along_l[j]
                gap = s_j[0] - al - front
                if s_j[0] <= ahead_of or gap > 80.0:
                    continue
                if aligned_l[j]:
                    if not in_corr_l[j][0]:
                        continue
                    dv = actor.v - max(0.0, speed_along_l[j])
                else:
                    # Crossing or oncoming: a stopped obstacle if it is (or will be within 3 s) in my corridor ahead.
                    only_now = committed and not vru_l[j]
                    hits = [
                        sv - al
                        for b, (sv, ic) in enumerate(zip(s_j, in_corr_l[j], strict=True))
                        if ic and sv - al > front - 1.0 and not (only_now and b)
                    ]
                    if not hits:
                        continue
                    gap = min(hits) - front
                    dv = actor.v
                acc = min(acc, idm_accel(actor.v, v0, gap, dv))
        out.append(_stop_lines_and_bounds(actor, v0, front, light_states, acc))
    return out


def _project_jobs(paths: list[tuple[Polyline, float]], counts: list[int], pts: np.ndarray):
    """:meth:`Polyline.project` of each job's ``counts[j]`` points (consecutive rows of ``pts``) on its path
    ``paths[j] = (path, s)`` in the window ``(s - 10, s + 100)``, all in one flat set of (point, segment) pairs:
    the same products, sums, clamps and first minimum per point as the path's own projection."""
    segs = [path.window_segments((s_ - 10.0, s_ + 100.0)) for path, s_ in paths]
    ax, ay, abx, aby, ln2, s0, lowfree, highfree = (np.concatenate([g[f] for g in segs]) for f in range(8))
    nseg = np.array([len(g[0]) for g in segs])
    job = np.repeat(np.arange(len(segs)), counts)  # per point
    row_m = nseg[job]
    row_seg0 = (np.cumsum(nseg) - nseg)[job]
    starts = np.cumsum(row_m) - row_m
    n_pairs = int(starts[-1] + row_m[-1])
    pair_row = np.repeat(np.arange(len(job)), row_m)
    local = np.arange(n_pairs) - starts[pair_row]
    g = row_seg0[pair_row] + local
    px, py = pts[pair_row, 0], pts[pair_row, 1]
    apx, apy = px - ax[g], py - ay[g]
    bx, by = abx[g], aby[g]
    raw = (apx * bx + apy * by) / ln2[g]
    lo_f, hi_f = lowfree[g], highfree[g]
    # Clamped to the segment, but a path's first segment extrapolates before its start, its last beyond its end,
    # and a one-segment path both ways (as Polyline.project).
    t = raw.clip(0.0, 1.0)
    t = np.where(lo_f, np.minimum(raw, 1.0), t)
    t = np.where(hi_f, np.maximum(raw, 0.0), t)
    t = np.where(lo_f & hi_f, raw, t)
    dx, dy = px - (ax[g] + bx * t), py - (ay[g] + by * t)
    d2 = dx * dx + dy * dy
    best = np.minimum.reduceat(d2, starts)
    jl = np.minimum.reduceat(np.where(d2 == best[pair_row], local, n_pairs), starts)
    p = starts + jl
    gj = row_seg0 + jl
    s = s0[gj] + t[p] * np.sqrt(ln2[gj])
    cross = abx[gj] * apy[p] - aby[gj] * apx[p]
    return s, np.sign(cross) * np.sqrt(d2[p])


def _heading_jobs(paths: list[Polyline], counts: list[int], s: np.ndarray) -> np.ndarray:
    """:meth:`Polyline.heading` of each job's points (``counts[j]`` consecutive values of ``s``) on its path, at
    once: one searchsorted over (job, arc length) keys in lexicographic order."""
    n = np.array([len(p.s) for p in paths])
    off = np.cumsum(n) - n
    keys = np.repeat(np.arange(len(paths)), n) + 1j * np.concatenate([p.s for p in paths])
    job = np.repeat(np.arange(len(paths)), counts)
    pos = np.searchsorted(keys, job + 1j * s, side="right")
    local = np.clip(pos - off[job] - 1, 0, n[job] - 2)
    yaw_off = np.cumsum(n - 1) - (n - 1)
    return np.concatenate([p._seg_yaw for p in paths])[yaw_off[job] + local]


def step_actor(actor: Actor, acc: float, t: float, dt: float) -> None:
    """Advance one actor by ``dt`` seconds (semi-implicit Euler, speed never negative)."""
    if actor.behaviour in ("parked", "stopped"):
        actor.v, actor.a = 0.0, 0.0
        return
    if t >= actor.stop_t:
        acc = -3.0  # a lead car braking to a stop
    if t < actor.go_t:
        actor.v, actor.a = 0.0, 0.0
        return
    if actor.behaviour == "walk":
        actor.v = actor.v0 if t >= actor.start_t else 0.0
        actor.a = 0.0
        actor.s += actor.v * dt
        return
    v_new = max(0.0, actor.v + acc * dt)
    actor.a = (v_new - actor.v) / dt
    actor.v = v_new
    actor.s += v_new * dt
