"""Road geometry of the synthetic world: polyline paths, lanes, roadblocks, intersections, traffic lights.

Everything is in the scene's *global* frame (metres, yaw CCW from +x). Traffic drives on the right. A scene map is
built in a local frame (the ego approaches along +x) and then moved by a random global pose, so that no consumer
can rely on axis-aligned coordinates.

Layouts: ``straight`` (one road), ``curve`` (straight - arc - straight), ``intersection`` (four arms with traffic
lights and left / straight / right lane connectors). 1-3 lanes per direction, oncoming lanes, parking shoulders.
Ids follow nuPlan's map layers (LANE, LANE_CONNECTOR, ROADBLOCK, ROADBLOCK_CONNECTOR, INTERSECTION, CARPARK_AREA).

Example:
    >>> p = Polyline.from_points([[0, 0], [10, 0], [20, 0]])
    >>> p.length
    20.0
    >>> s, d = p.project(np.array([[5.0, 2.0]]))
    >>> float(s[0]), float(d[0])
    (5.0, 2.0)
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

LANE_WIDTH = 3.5
SHOULDER_WIDTH = 2.5
SIDEWALK_WIDTH = 3.0


@dataclass
class Polyline:
    """A polyline float[N, 2] with arc length ``s`` float[N] and heading ``yaw`` float[N] (rad)."""

    xy: np.ndarray
    s: np.ndarray
    yaw: np.ndarray

    @classmethod
    def from_points(cls, pts) -> Polyline:
        xy = np.asarray(pts, dtype=float)
        keep = np.r_[True, np.hypot(*np.diff(xy, axis=0).T) > 1e-6]
        xy = xy[keep]
        if len(xy) > 2:
            # Drop interior points on straight stretches (fewer segments, same geometry).
            u = np.diff(xy, axis=0)
            u /= np.hypot(u[:, 0], u[:, 1])[:, None]
            bend = np.abs(u[:-1, 0] * u[1:, 1] - u[:-1, 1] * u[1:, 0]) > 1e-7
            xy = xy[np.r_[True, bend, True]]
        seg = np.diff(xy, axis=0)
        s = np.r_[0.0, np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))]
        yaw_seg = np.arctan2(seg[:, 1], seg[:, 0])
        yaw = np.r_[yaw_seg, yaw_seg[-1]]
        return cls(xy, s, yaw)

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def pose(self, s) -> np.ndarray:
        """float[..., 3] (x, y, yaw) at arc lengths ``s``; extrapolated linearly beyond both ends."""
        if isinstance(s, float | int):
            return self._pose1(float(s))
        s = np.asarray(s, dtype=float)
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2)
        t = (s - self.s[i]) / (self.s[i + 1] - self.s[i])
        p0, p1 = self.xy[i], self.xy[i + 1]
        xy = p0 + (p1 - p0) * t[..., None]
        yaw = np.arctan2(p1[..., 1] - p0[..., 1], p1[..., 0] - p0[..., 0])
        return np.concatenate([xy, yaw[..., None]], axis=-1)

    def heading(self, s: np.ndarray) -> np.ndarray:
        """float[...] the yaw of :meth:`pose` at arc lengths ``s`` (its segment's heading), without the positions."""
        i = (np.searchsorted(self.s, s, side="right") - 1).clip(0, len(self.s) - 2)
        return self._seg_yaw[i]

    def _pose1(self, s: float) -> np.ndarray:
        return np.array(self.pose_tuple(s))

    def pose_tuple(self, s: float) -> tuple[float, float, float]:
        """:meth:`pose` at one arc length ``s`` as Python floats (x, y, yaw)."""
        i = min(max(bisect.bisect_right(self._s_list, s) - 1, 0), len(self._s_list) - 2)
        s0, s1 = self._s_list[i], self._s_list[i + 1]
        (x0, y0), (x1, y1) = self._xy_list[i], self._xy_list[i + 1]
        t = (s - s0) / (s1 - s0)
        return x0 + (x1 - x0) * t, y0 + (y1 - y0) * t, math.atan2(y1 - y0, x1 - x0)

    def __post_init__(self) -> None:
        self._s_list = self.s.tolist()
        self._xy_list = self.xy.tolist()
        self._seg_cache: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        d = self.xy[1:] - self.xy[:-1]  # the same differences and arctan2 as pose() takes of a segment
        self._seg_yaw = np.arctan2(d[:, 1], d[:, 0])

    def project(self, pts: np.ndarray, window: tuple[float, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Arc length and signed lateral offset (left +) of float[K, 2] points (nearest segment).

        ``window`` = (s_lo, s_hi) restricts the search to that stretch of the path (a speed-up for long paths).
        """
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        lo, hi = 0, len(self.xy) - 1
        if window is not None:
            lo = min(max(0, bisect.bisect_left(self._s_list, window[0]) - 1), len(self.xy) - 2)
            hi = min(len(self.xy) - 1, max(lo + 1, bisect.bisect_left(self._s_list, window[1]) + 1))
        ax, ay, abx, aby, ln2 = self._segments(lo, hi)
        # The x and y components apart (float[K, M] each): the same products and sums as the dot products of
        # (K, M, 2) arrays (einsum gave 0.0 where a dot product is -0.0; t's sign of zero reaches no output).
        px, py = pts[:, :1], pts[:, 1:]
        apx, apy = px - ax, py - ay
        raw = (apx * abx + apy * aby) / ln2
        first, last = lo == 0, hi == len(self.xy) - 1
        if len(ln2) == 1 and first and last:
            t = raw  # a single segment extrapolates both ways
        else:
            # Clamp to the segment, but let the first and last segments extrapolate beyond the ends.
            t = raw.clip(0.0, 1.0)
            if first:
                t[:, 0] = np.minimum(raw[:, 0], 1.0)
            if last:
                t[:, -1] = np.maximum(raw[:, -1], 0.0)
        dx, dy = px - (ax + abx * t), py - (ay + aby * t)
        d2 = dx * dx + dy * dy
        j = d2.argmin(1)
        k = np.arange(len(pts))
        seglen = np.sqrt(ln2[j])
        s = self.s[lo + j] + t[k, j] * seglen
        cross = abx[j] * apy[k, j] - aby[j] * apx[k, j]
        d = np.sign(cross) * np.sqrt(d2[k, j])
        return s, d

    def window_segments(self, window: tuple[float, float]) -> tuple[np.ndarray, ...]:
        """The segments :meth:`project` searches for ``window``: start x, start y, vector x, vector y, squared length,
        arc length at the start, float[M] each; and bool[M] each: the first segment extrapolates before the path's
        start, the last beyond its end (cached per window)."""
        lo = min(max(0, bisect.bisect_left(self._s_list, window[0]) - 1), len(self.xy) - 2)
        hi = min(len(self.xy) - 1, max(lo + 1, bisect.bisect_left(self._s_list, window[1]) + 1))
        seg = self._seg_cache.get(("w", lo, hi))
        if seg is None:
            m = hi - lo
            low, high = np.zeros(m, bool), np.zeros(m, bool)
            low[0], high[-1] = lo == 0, hi == len(self.xy) - 1
            seg = self._seg_cache[("w", lo, hi)] = (*self._segments(lo, hi), self.s[lo:hi].copy(), low, high)
        return seg

    def _segments(self, lo: int, hi: int) -> tuple[np.ndarray, ...]:
        """Segments ``lo..hi-1``: start x, start y, vector x, vector y, squared length, float[M] each (cached: the
        actors project onto the same stretch of their path step after step)."""
        seg = self._seg_cache.get((lo, hi))
        if seg is None:
            a = self.xy[lo:hi]
            ab = self.xy[lo + 1 : hi + 1] - a
            seg = self._seg_cache[(lo, hi)] = (
                a[:, 0].copy(),
                a[:, 1].copy(),
                ab[:, 0].copy(),
                ab[:, 1].copy(),
                (ab**2).sum(1),
            )
        return seg

    def offset(self, d: float) -> Polyline:
        """The parallel path ``d`` metres to the left (negative: right)."""
        n = np.stack([-np.sin(self.yaw), np.cos(self.yaw)], axis=1)
        return Polyline.from_points(self.xy + d * n)

    def reversed(self) -> Polyline:
        return Polyline.from_points(self.xy[::-1])

    def curvature(self, window: float = 3.0) -> np.ndarray:
        """float[N] signed curvature (1/m, left +) at each vertex: the heading change there divided by the shorter
        adjacent segment, or by ``window`` metres where both are longer.

        A polyline sampled along an arc every ``window`` metres or less reads exactly ``1 / radius``, whatever the
        spacing (straights keep only their end points, turns have a vertex every metre or two); a lone kink of
        angle ``a`` between long segments reads as a corner of radius ``window / a``. The end vertices read 0.
        """
        k = np.zeros(len(self.s))
        if len(self.s) < 3:
            return k
        dyaw = np.angle(np.exp(1j * np.diff(self.yaw[:-1])))  # turn at interior vertex j, from segment j-1 to j
        seg = np.diff(self.s)
        k[1:-1] = dyaw / np.minimum(np.minimum(seg[:-1], seg[1:]), window)
        return k

    def transformed(self, pose: tuple[float, float, float]) -> Polyline:
        c, s_ = math.cos(pose[2]), math.sin(pose[2])
        r = np.array([[c, -s_], [s_, c]])
        return Polyline.from_points(self.xy @ r.T + np.array(pose[:2]))

    @staticmethod
    def concat(paths: list[Polyline]) -> Polyline:
        return Polyline.from_points(np.concatenate([p.xy for p in paths]))


def strip_polygon(path: Polyline, left: float, right: float) -> np.ndarray:
    """float[M, 2] polygon between lateral offsets ``right`` < ``left`` of ``path`` (closed implicitly)."""
    return np.concatenate([path.offset(right).xy, path.offset(left).xy[::-1]])


def curvature_path(
    start: tuple[float, float, float], segments: list[tuple[float, float]], step: float = 2.0
) -> Polyline:
    """Integrate a piecewise-constant curvature profile ``[(length, kappa), ...]`` from pose ``start``."""
    x, y, yaw = start
    pts = [(x, y)]
    for length, kappa in segments:
        n = max(1, int(round(length / step)))
        ds = length / n
        for _ in range(n):
            yaw_mid = yaw + 0.5 * kappa * ds
            x, y = x + ds * math.cos(yaw_mid), y + ds * math.sin(yaw_mid)
            yaw += kappa * ds
            pts.append((x, y))
    return Polyline.from_points(pts)


def connector_path(p0, h0: float, p1, h1: float, step: float = 1.0) -> Polyline:
    """The lane connector shape from pose (p0, h0) to (p1, h1): a quintic Hermite curve with zero curvature at both
    ends, so a turn's curvature rises and falls smoothly (as on a clothoid) instead of jumping where the connector
    meets its lanes; a cubic Bezier's jump there made the NAVSIM LQR tracker overshoot a turn's exit."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    chord = float(np.hypot(*(p1 - p0)))
    # Tangent length 1.05 x chord: peak curvature of a 90-degree turn within 0.5 % of the lowest (1.075 x chord);
    # the tightest radius is then 0.85 x the circular arc's.
    v0 = 1.05 * chord * np.array([math.cos(h0), math.sin(h0)])
    v1 = 1.05 * chord * np.array([math.cos(h1), math.sin(h1)])
    n = max(4, int(1.2 * chord / step) + 1)
    t = np.linspace(0, 1, n)[:, None]
    t3, t4, t5 = t**3, t**4, t**5
    pts = (
        (1 - 10 * t3 + 15 * t4 - 6 * t5) * p0
        + (t - 6 * t3 + 8 * t4 - 3 * t5) * v0
        + (-4 * t3 + 7 * t4 - 3 * t5) * v1
        + (10 * t3 - 15 * t4 + 6 * t5) * p1
    )
    return Polyline.from_points(pts)


@dataclass
class Lane:
    """One lane (or lane connector) with its centreline, the roadblock it belongs to and what follows it."""

    id: str
    roadblock: str
    path: Polyline
    layer: str  # "LANE" | "LANE_CONNECTOR"
    width: float = LANE_WIDTH
    successors: list[str] = field(default_factory=list)
    light: str | None = None  # the traffic light guarding the entry of this connector
    turn: str = "straight"  # straight | left | right (connectors)


@dataclass
class TrafficLight:
    """A signal with a fixed cycle: green, yellow, red; ``offset_s`` shifts the cycle; ``pose`` for rendering."""

    id: str
    green_s: float
    yellow_s: float
    red_s: float
    offset_s: float
    pose: tuple[float, float, float]  # where the signal head stands (x, y, facing yaw)

    def state(self, t: float) -> str:
        c = (t + self.offset_s) % (self.green_s + self.yellow_s + self.red_s)
        return "green" if c < self.green_s else "yellow" if c < self.green_s + self.yellow_s else "red"


@dataclass
class RoadMap:
    """All map elements of one scene (global frame)."""

    lanes: dict[str, Lane]
    roadblocks: dict[str, tuple[str, np.ndarray]]  # id -> (layer ROADBLOCK|ROADBLOCK_CONNECTOR, polygon)
    areas: list[tuple[str, str, np.ndarray]]  # (id, layer INTERSECTION|CARPARK_AREA, polygon)
    lights: dict[str, TrafficLight]
    markings: list[tuple[str, np.ndarray]]  # (kind: dash|solid|yellow|stop, polyline float[N, 2])
    shoulders: list[Polyline]  # parking shoulders (centre of the shoulder, driving direction)
    walkways: list[np.ndarray]  # sidewalk polygons (not drivable)
    sidewalks: list[Polyline]  # sidewalk centre lines
    speed_limit: float = 13.9
    half_size: float = 0.0  # intersection half size (0: no intersection)

    def route_path(self, lane_ids: list[str]) -> Polyline:
        return Polyline.concat([self.lanes[i].path for i in lane_ids])


class _Builder:
    def __init__(self) -> None:
        self.lanes: dict[str, Lane] = {}
        self.roadblocks: dict[str, tuple[str, np.ndarray]] = {}
        self.areas: list[tuple[str, str, np.ndarray]] = []
        self.lights: dict[str, TrafficLight] = {}
        self.markings: list[tuple[str, np.ndarray]] = []
        self.shoulders: list[Polyline] = []
        self.walkways: list[np.ndarray] = []
        self.sidewalks: list[Polyline] = []
        self.half_size = 0.0
        self._next = 1000

    def new_id(self) -> str:
        self._next += 1
        return str(self._next)

    def carriageway(self, ref: Polyline, n: int, shoulder: bool) -> tuple[list[str], list[str]]:
        """Two directions of ``n`` lanes around reference line ``ref``; returns (forward ids, backward ids)."""
        w = LANE_WIDTH
        ids = {}
        for direction, sign in (("f", -1.0), ("b", 1.0)):
            rb = self.new_id()
            lane_ids = []
            for i in range(n):
                centre = ref.offset(sign * (i + 0.5) * w)
                if direction == "b":
                    centre = centre.reversed()
                lid = self.new_id()
                self.lanes[lid] = Lane(lid, rb, centre, "LANE")
                lane_ids.append(lid)
            self.roadblocks[rb] = ("ROADBLOCK", strip_polygon(ref, max(0.0, sign * n * w), min(0.0, sign * n * w)))
            ids[direction] = lane_ids
            for i in range(1, n):
                self.markings.append(("dash", ref.offset(sign * i * w).xy))
            self.markings.append(("solid", ref.offset(sign * n * w).xy))
            edge = n * w
            if shoulder:
                lo, hi = sorted((sign * n * w, sign * (n * w + SHOULDER_WIDTH)))
                self.areas.append((self.new_id(), "CARPARK_AREA", strip_polygon(ref, hi, lo)))
                sh = ref.offset(sign * (n * w + SHOULDER_WIDTH / 2))
                self.shoulders.append(sh.reversed() if direction == "b" else sh)
                edge += SHOULDER_WIDTH
            # Sidewalks: not drivable, drawn by the renderer and walked by pedestrians.
            lo, hi = sorted((sign * edge, sign * (edge + SIDEWALK_WIDTH)))
            self.walkways.append(strip_polygon(ref, hi, lo))
            walk = ref.offset(sign * (edge + SIDEWALK_WIDTH / 2))
            self.sidewalks.append(walk.reversed() if direction == "b" else walk)
        self.markings.append(("yellow", ref.offset(0.12).xy))
        self.markings.append(("yellow", ref.offset(-0.12).xy))
        return ids["f"], ids["b"]

    def build(self, speed_limit: float) -> RoadMap:
        return RoadMap(
            self.lanes,
            self.roadblocks,
            self.areas,
            self.lights,
            self.markings,
            self.shoulders,
            self.walkways,
            self.sidewalks,
            speed_limit,
            self.half_size,
        )


def linear_road(n_lanes: int, length: float, curve_angle: float, shoulder: bool, speed_limit: float) -> RoadMap:
    """A road from x = -length/3 along +x; ``curve_angle`` != 0 inserts an arc (rad, + = left) in the middle."""
    b = _Builder()
    third = length / 3
    segs = [(length, 0.0)] if curve_angle == 0.0 else [(third, 0.0), (third, curve_angle / third), (third, 0.0)]
    ref = curvature_path((-third, 0.0, 0.0), segs)
    fwd, bwd = b.carriageway(ref, n_lanes, shoulder)
    return b.build(speed_limit)


def intersection_road(
    n_lanes: int,
    arm_length: float,
    shoulder: bool,
    speed_limit: float,
    cycle: tuple[float, float, float],
    phase: float,
) -> RoadMap:
    """A four-arm signalised intersection centred at the origin; the ego arm comes from -x.

    Arms are indexed by outward direction: 0 east, 1 north, 2 west, 3 south. Connectors from every inbound
    lane go straight; the rightmost also turns right, the leftmost also turns left. East-west signals share a
    phase; north-south signals run ``green + yellow`` seconds later.
    """
    b = _Builder()
    w = LANE_WIDTH
    # Half size of the intersection box: the kerb corner 9 m beyond the outermost lane makes a right turn of radius
    # ~10.75 m (connector peak ~9 m), taken at ~3.7 m/s; a 2 m margin made 3.75 m turns that NAVSIM's LQR tracker
    # could not follow on the logged human's path (DAC and comfort failures; tests/unit/world/test_turn_realism.py).
    hw = n_lanes * w + 9.0
    b.half_size = hw
    inbound: dict[int, list[str]] = {}
    outbound: dict[int, list[str]] = {}
    green, yellow, red = cycle
    for arm in range(4):
        th = arm * math.pi / 2
        u = np.array([math.cos(th), math.sin(th)])
        # Reference line of the arm runs outward; "forward" lanes (right of the reference) are the outbound ones.
        ref = Polyline.from_points([u * hw, u * (hw + arm_length)])
        out_ids, in_ids = b.carriageway(ref, n_lanes, shoulder)
        outbound[arm], inbound[arm] = out_ids, in_ids
        # Stop line across the inbound lanes (at the intersection edge).
        n = np.array([-u[1], u[0]])
        b.markings.append(("stop", np.stack([u * (hw + 0.3), u * (hw + 0.3) + n * n_lanes * w])))
        # The signal head stands on the far right corner of the box, facing the approaching traffic.
        head = -u * hw + n * (n_lanes * w + 1.0)
        lid = f"tl{arm}"
        offset = phase + (0.0 if arm % 2 == 0 else green + yellow)
        b.lights[lid] = TrafficLight(lid, green, yellow, red, -offset, (float(head[0]), float(head[1]), th))
    b.areas.append((b.new_id(), "INTERSECTION", np.array([[-hw, -hw], [hw, -hw], [hw, hw], [-hw, hw]])))
    for a in range(4):
        moves = [((a + 2) % 4, "straight"), ((a + 1) % 4, "right"), ((a + 3) % 4, "left")]
        for target, turn in moves:
            if turn == "straight":
                pairs = [(i, i) for i in range(n_lanes)]
            elif turn == "right":
                pairs = [(n_lanes - 1, n_lanes - 1)]
            else:
                pairs = [(0, 0)]
            rbc = b.new_id()
            polys = []
            for i, j in pairs:
                src, dst = b.lanes[inbound[a][i]], b.lanes[outbound[target][j]]
                p0, p3 = src.path.xy[-1], dst.path.xy[0]
                conn = connector_path(p0, src.path.yaw[-1], p3, dst.path.yaw[0])
                cid = b.new_id()
                b.lanes[cid] = Lane(cid, rbc, conn, "LANE_CONNECTOR", successors=[dst.id], light=f"tl{a}", turn=turn)
                src.successors.append(cid)
                polys.append(strip_polygon(conn, w / 2, -w / 2))
            b.roadblocks[rbc] = ("ROADBLOCK_CONNECTOR", polys[0] if len(polys) == 1 else _hull(polys))
    return b.build(speed_limit)


def _hull(polys: list[np.ndarray]) -> np.ndarray:
    from shapely.geometry import MultiPoint

    hull = MultiPoint(np.concatenate(polys)).convex_hull
    return np.asarray(hull.exterior.coords)[:-1]


def transform_map(m: RoadMap, pose: tuple[float, float, float]) -> RoadMap:
    """Move every element of ``m`` by the rigid transform ``pose`` (local -> global)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    r = np.array([[c, -s], [s, c]])
    t = np.array(pose[:2])

    def tf(a: np.ndarray) -> np.ndarray:
        return a @ r.T + t

    lanes = {
        k: Lane(v.id, v.roadblock, v.path.transformed(pose), v.layer, v.width, v.successors, v.light, v.turn)
        for k, v in m.lanes.items()
    }
    lights = {}
    for k, lt in m.lights.items():
        x, y = tf(np.array(lt.pose[:2]))
        lights[k] = TrafficLight(lt.id, lt.green_s, lt.yellow_s, lt.red_s, lt.offset_s, (x, y, lt.pose[2] + pose[2]))
    return RoadMap(
        lanes,
        {k: (layer, tf(p)) for k, (layer, p) in m.roadblocks.items()},
        [(i, layer, tf(p)) for i, layer, p in m.areas],
        lights,
        [(kind, tf(p)) for kind, p in m.markings],
        [p.transformed(pose) for p in m.shoulders],
        [tf(p) for p in m.walkways],
        [p.transformed(pose) for p in m.sidewalks],
        m.speed_limit,
        m.half_size,
    )


def lane_at(m: RoadMap, xy, yaw: float, layer: str = "LANE") -> str | None:
    """Id of the lane of ``layer`` whose centreline passes nearest to ``xy`` with a heading within 45 deg."""
    best, best_d = None, 1e9
    for lane in m.lanes.values():
        if lane.layer != layer:
            continue
        s, d = lane.path.project(np.asarray(xy, float)[None])
        if not (-1.0 <= s[0] <= lane.path.length + 1.0) or abs(d[0]) > lane.width / 2 + 0.5:
            continue
        h = lane.path.pose(s[0])[2]
        if abs((h - yaw + math.pi) % (2 * math.pi) - math.pi) < math.pi / 4 and abs(d[0]) < best_d:
            best, best_d = lane.id, abs(d[0])
    return best
