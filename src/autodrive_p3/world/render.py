"""A small numpy + PIL rasteriser for the world's cameras.

What a frame shows: a sky gradient and terrain split at the horizon; ground polygons (sidewalks, asphalt of
lanes, connectors and the intersection box, parking shoulders) chunked into short quads; lane markings (dashed
white between lanes, double yellow centre line, solid white edges, stop lines); buildings; traffic lights (pole,
housing, the lit lamp); and every actor as shaded 3D parts whose shape and colours depend on the class (a car
has a body and a glass cabin, a bus is tall with a window band, a truck has a cab and a cargo box, a cyclist and a
motorcyclist have a low frame and a rider, a pedestrian has legs, a torso and a head).

Visibility: ground layers are drawn in a fixed order, then objects far to near (painter's order), faces facing
away from the camera culled, polygons crossing the near plane clipped, so nearer objects occlude farther ones.
Everything is deterministic: the same inputs give the same pixels.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from PIL import Image, ImageDraw

from autodrive_p3.world.camera import Camera, world_to_ego
from autodrive_p3.world.roads import LANE_WIDTH, SHOULDER_WIDTH, SIDEWALK_WIDTH, Polyline, RoadMap

NEAR = 0.3
FAR = 160.0
SKY_TOP, SKY_HORIZON, TERRAIN = (92, 140, 206), (196, 214, 232), (104, 116, 84)
GROUND_COLOURS = {
    "walk": (168, 166, 158),
    "carpark": (92, 92, 96),
    "road": (70, 71, 74),
    "junction": (74, 74, 77),
    "dash": (232, 232, 226),
    "solid": (232, 232, 226),
    "stop": (240, 240, 236),
    "yellow": (226, 190, 48),
}
CAR_PAINT = [
    (180, 30, 34),
    (30, 60, 150),
    (200, 200, 204),
    (235, 235, 235),
    (30, 30, 34),
    (90, 110, 90),
    (120, 30, 90),
]
GLASS = (40, 52, 66)
SKIN = (224, 182, 150)
CLOTHES = [(200, 60, 50), (50, 90, 180), (230, 200, 60), (60, 140, 80), (200, 200, 200), (150, 60, 160)]
SUN = np.array([0.35, -0.45, 0.82]) / np.linalg.norm([0.35, -0.45, 0.82])


@dataclass(frozen=True)
class Obj:
    """An object to draw: class, box centre pose on the ground, size, and a key that picks its colours."""

    cls: str
    x: float
    y: float
    yaw: float
    length: float
    width: float
    height: float
    key: str = ""
    light_state: str = ""  # traffic lights only


def _palette(key: str, colours: list) -> tuple[int, int, int]:
    return colours[_key_hash(key) % len(colours)]


@lru_cache(maxsize=4096)
def _key_hash(key: str) -> int:  # cached: every object asks for it in every camera of every frame
    return int(hashlib.md5(key.encode()).hexdigest()[:6], 16)


def object_parts(o: Obj) -> list[tuple[float, float, float, float, float, float, tuple[int, int, int]]]:
    """Sub-boxes (dx, dy, z_bottom, length, width, height, colour) of an object, in its own frame, drawn in order."""
    L, W, H = o.length, o.width, o.height
    if o.cls == "car":
        paint = _palette(o.key, CAR_PAINT)
        return [(0.0, 0.0, 0.15, L, W, 0.55 * H, paint), (-0.08 * L, 0.0, 0.7 * H, 0.55 * L, 0.9 * W, 0.3 * H, GLASS)]
    if o.cls == "bus":
        body = _palette(o.key, [(230, 170, 30), (200, 40, 40), (40, 120, 190)])
        return [
            (0.0, 0.0, 0.25, L, W, H - 0.25, body),
            (0.0, 0.0, 0.55 * H, L + 0.04, W + 0.04, 0.25 * H, GLASS),
        ]
    if o.cls == "truck":
        cab, cargo = _palette(o.key, [(235, 235, 235), (40, 80, 160), (180, 40, 30)]), (150, 128, 100)
        cab_l = min(2.2, 0.3 * L)
        return [
            (L / 2 - cab_l / 2, 0.0, 0.3, cab_l, W, 0.8 * H, cab),
            (L / 2 - 0.2 * cab_l, 0.0, 0.55 * H, 0.42 * cab_l, W * 0.96, 0.22 * H, GLASS),
            (-cab_l / 2 - 0.1, 0.0, 0.3, L - cab_l - 0.2, W, H - 0.3, cargo),
        ]
    if o.cls in ("bicycle", "motorcycle"):
        frame = (40, 40, 44) if o.cls == "bicycle" else (20, 20, 22)
        shirt = _palette(o.key, CLOTHES)
        low = 0.5 if o.cls == "bicycle" else 0.65
        return [
            (0.0, 0.0, 0.05, L, 0.12 if o.cls == "bicycle" else 0.5 * W, low, frame),
            (-0.1 * L, 0.0, low, 0.35, 0.45, 0.55 * H - low + 0.4, shirt),
            (-0.1 * L, 0.0, 0.5 * H + 0.4, 0.24, 0.24, 0.24, (60, 60, 60) if o.cls == "motorcycle" else SKIN),
        ]
    if o.cls == "pedestrian":
        shirt = _palette(o.key, CLOTHES)
        return [
            (0.0, 0.0, 0.0, 0.3, 0.4, 0.45 * H, (40, 50, 80)),
            (0.0, 0.0, 0.45 * H, 0.35, 0.5, 0.4 * H, shirt),
            (0.0, 0.0, 0.85 * H, 0.22, 0.22, 0.15 * H, SKIN),
        ]
    if o.cls == "building":
        wall = _palette(o.key, [(186, 170, 150), (160, 160, 168), (200, 190, 170), (140, 120, 110)])
        return [(0.0, 0.0, 0.0, L, W, H, wall)]
    if o.cls == "traffic_light":
        lamp = {"red": (255, 40, 30), "yellow": (255, 200, 40), "green": (40, 230, 90)}
        dim = (45, 45, 45)
        parts = [(0.0, 0.0, 0.0, 0.18, 0.18, 4.2, (90, 90, 95)), (0.0, 0.0, 3.2, 0.35, 0.45, 1.25, (25, 25, 28))]
        for i, state in enumerate(("red", "yellow", "green")):
            colour = lamp[state] if o.light_state == state else dim
            parts.append((0.19, 0.0, 4.1 - 0.4 * (i + 1) + 0.05, 0.05, 0.3, 0.3, colour))
        return parts
    raise ValueError(f"no look for class {o.cls!r}")


def strip_quads(path: Polyline, left: float, right: float, step: float = 4.0, on: float = 0.0, off: float = 0.0):
    """float[Q, 4, 2] quads covering ``path`` between lateral offsets; ``on``/``off`` > 0 makes dashes."""
    if on > 0:
        starts = np.arange(0.0, path.length - on, on + off)
        s0, s1 = starts, starts + on
    else:
        edges = np.r_[np.arange(0.0, path.length, step), path.length]
        s0, s1 = edges[:-1], edges[1:]
    if len(s0) == 0:
        return np.zeros((0, 4, 2))
    p0, p1 = path.pose(s0), path.pose(s1)

    def at(p, d):
        return p[:, :2] + d * np.stack([-np.sin(p[:, 2]), np.cos(p[:, 2])], axis=1)

    return np.stack([at(p0, right), at(p1, right), at(p1, left), at(p0, left)], axis=1)


@dataclass
class StaticScene:
    """Pre-chunked ground quads float[Q, 4, 2] with colours uint8[Q, 3] (draw order) and building objects."""

    quads: np.ndarray
    colours: np.ndarray
    buildings: list[Obj]
    # The ground and buildings in the ego frame of the last pose rendered: the cameras of one frame share it.
    _last: tuple = field(default=(), repr=False, compare=False)

    def in_ego_frame(self, ego: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(float[Q', 3] ground quads within FAR, uint8[Q', 3] their colours, float[B, 2] building centres), all
        in the ego frame of rear-axle pose ``ego``."""
        key = np.asarray(ego, float).tobytes()
        if not self._last or self._last[0] != key:
            q = world_to_ego(self.quads, ego)
            near = (np.abs(q[..., 0]) < FAR).all(1) & (np.abs(q[..., 1]) < FAR).all(1)
            q3 = np.concatenate([q[near], np.zeros((*q[near].shape[:2], 1))], axis=2)
            blds = world_to_ego(np.array([(o.x, o.y) for o in self.buildings]).reshape(-1, 2), ego)
            self._last = (key, q3, self.colours[near], blds)
        return self._last[1:]


def prepare_static(m: RoadMap, buildings: list[Obj]) -> StaticScene:
    """Chunk the map's ground layers into quads once per scene."""
    layers: list[tuple[np.ndarray, str]] = []
    for walk in m.sidewalks:
        layers.append((strip_quads(walk, SIDEWALK_WIDTH / 2, -SIDEWALK_WIDTH / 2), "walk"))
    for sh in m.shoulders:
        layers.append((strip_quads(sh, SHOULDER_WIDTH / 2 + 0.05, -SHOULDER_WIDTH / 2 - 0.05), "carpark"))
    for lane in m.lanes.values():
        w = LANE_WIDTH / 2 + 0.05
        layers.append((strip_quads(lane.path, w, -w, step=3.0 if lane.layer == "LANE_CONNECTOR" else 4.0), "road"))
    for _, layer, poly in m.areas:
        if layer == "INTERSECTION":
            (x0, y0), (x1, y1), (x2, y2) = poly[0], poly[1], poly[3]
            u, v = np.array([x1 - x0, y1 - y0]), np.array([x2 - x0, y2 - y0])
            g = np.linspace(0, 1, 5)
            q = [
                [
                    poly[0] + u * a + v * b,
                    poly[0] + u * a2 + v * b,
                    poly[0] + u * a2 + v * b2,
                    poly[0] + u * a + v * b2,
                ]
                for a, a2 in zip(g[:-1], g[1:], strict=True)
                for b, b2 in zip(g[:-1], g[1:], strict=True)
            ]
            layers.append((np.array(q), "junction"))
    for kind, line in m.markings:
        path = Polyline.from_points(line)
        half = 0.2 if kind == "stop" else 0.08
        if kind == "dash":
            layers.append((strip_quads(path, half, -half, on=3.0, off=6.0), kind))
        else:
            layers.append((strip_quads(path, half, -half), kind))
    quads = np.concatenate([q for q, _ in layers if len(q)])
    colours = np.concatenate([np.tile(GROUND_COLOURS[k], (len(q), 1)) for q, k in layers if len(q)]).astype(np.uint8)
    return StaticScene(quads, colours, buildings)


@lru_cache(maxsize=8)
def _background(width: int, height: int, horizon: float) -> Image.Image:
    img = np.empty((height, width, 3), dtype=np.uint8)
    rows = np.arange(height)[:, None]
    t = np.clip(rows / max(horizon, 1.0), 0, 1)
    sky = (1 - t) * np.array(SKY_TOP) + t * np.array(SKY_HORIZON)
    img[:] = np.where(rows < horizon, sky, np.array(TERRAIN))[:, None, :].astype(np.uint8)
    return Image.fromarray(img)


def _clip_project(poly: list, k: tuple[float, float, float, float], lim: tuple[float, float, float, float]):
    """Sutherland-Hodgman clip of a camera-frame polygon [[x, y, z], ...] against z = NEAR, projected to pixels
    ``k`` = (fx, cx, fy, cy) and clipped to ``lim`` = (u_lo, u_hi, v_lo, v_hi): [u0, v0, u1, v1, ...].

    Python floats: a few vertices each, so per-polygon numpy calls cost more than the arithmetic (the same IEEE
    operations in the same order, hence the same pixels as the numpy version it replaced).
    """
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ina, inb = a[2] > NEAR, b[2] > NEAR
        if ina:
            out.append(a)
        if ina != inb:
            t = (NEAR - a[2]) / (b[2] - a[2])
            out.append((a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2])))
    if len(out) < 3:
        return None
    fx, cx, fy, cy = k
    u_lo, u_hi, v_lo, v_hi = lim
    pts = []
    for x, y, z in out:
        pts.append(min(max(fx * x / z + cx, u_lo), u_hi))
        pts.append(min(max(fy * y / z + cy, v_lo), v_hi))
    return pts


def _draw_polys(draw: ImageDraw.ImageDraw, cam: Camera, polys_cam: np.ndarray, colours: np.ndarray) -> None:
    """Project and fill camera-frame polygons float[P, V, 3] (clipped at the near plane) in the given order."""
    if len(polys_cam) == 0:
        return
    z = polys_cam[..., 2]
    k = cam.K
    zz = np.maximum(z, NEAR)
    u = k[0, 0] * polys_cam[..., 0] / zz + k[0, 2]
    v = k[1, 1] * polys_cam[..., 1] / zz + k[1, 2]
    front = z > NEAR
    full = front.all(1)
    # Cull: entirely behind, beyond FAR, or (when fully in front) entirely off one side of the image.
    keep = front.any(1) & (z < FAR).any(1)
    keep &= ~full | ((u.max(1) >= 0) & (u.min(1) <= cam.width) & (v.max(1) >= 0) & (v.min(1) <= cam.height))
    # Skip slivers smaller than a tenth of a pixel (far away ground quads).
    u_next, v_next = np.concatenate([u[:, 1:], u[:, :1]], 1), np.concatenate([v[:, 1:], v[:, :1]], 1)  # np.roll
    area = 0.5 * np.abs((u * v_next - u_next * v).sum(1))
    keep &= ~full | (area > 0.1)
    w_lim, h_lim = 4 * cam.width, 4 * cam.height
    # Keep coordinates in a sane range for PIL (points very close to the near plane project far away). Clipped and
    # turned into Python lists for the drawn polygons at once: the per-polygon numpy calls were most of a frame's
    # time.
    idx = np.flatnonzero(keep)
    if not len(idx):
        return
    flat = np.stack([np.clip(u[idx], -w_lim, w_lim + cam.width), np.clip(v[idx], -h_lim, h_lim + cam.height)], -1)
    flat = flat.reshape(len(idx), -1).tolist()
    c = colours[idx].astype(np.int64)
    keys = (c[:, 0] | (c[:, 1] << 8) | (c[:, 2] << 16)).tolist()  # one int per colour: its ink's key
    full_kept = full[idx].tolist()
    cut = np.flatnonzero(~full[idx])
    partial = dict(zip(cut.tolist(), polys_cam[idx[cut]].tolist(), strict=True))
    kk = (float(k[0, 0]), float(k[0, 2]), float(k[1, 1]), float(k[1, 2]))
    lim = (float(-w_lim), float(w_lim + cam.width), float(-h_lim), float(h_lim + cam.height))
    # ImageDraw.polygon(pts, fill=colour) is core.draw_polygon(pts, core.draw_ink(colour), 1) (Pillow's own code;
    # Pillow is pinned in pyproject.toml), called here directly with each colour's ink made once: the same pixels,
    # without the wrapper's per-polygon colour handling (a fifth of the polygon calls' time).
    core, inks = draw.draw, {}
    for j in range(len(idx)):
        if full_kept[j]:
            pts = flat[j]
        else:
            pts = _clip_project(partial[j], kk, lim)
            if pts is None:
                continue
        key = keys[j]
        ink = inks.get(key)
        if ink is None:
            ink = inks[key] = core.draw_ink((key & 255, (key >> 8) & 255, key >> 16))
        core.draw_polygon(pts, ink, 1)


# Faces of a box as corner indices (box_corners order: bottom 0-3, top 4-7) with their outward normal in the
# box frame: +x front, -x back, +y left, -y right, +z top.
_FACES = [
    ([0, 1, 5, 4], (1, 0, 0)),
    ([2, 3, 7, 6], (-1, 0, 0)),
    ([3, 0, 4, 7], (0, 1, 0)),
    ([1, 2, 6, 5], (0, -1, 0)),
    ([4, 5, 6, 7], (0, 0, 1)),
]


_FACE_IDX = np.array([f for f, _ in _FACES])
_FACE_N = np.array([n for _, n in _FACES], dtype=float)


def _object_polys(objs: list[Obj], ego: np.ndarray, cam: Camera, sun_ego: np.ndarray):
    """Visible, shaded faces of every part of ``objs`` in draw order: (float[F, 4, 3] camera frame, uint8[F, 3])."""
    rows = []
    for o in objs:
        c, s = math.cos(o.yaw), math.sin(o.yaw)
        for dx, dy, zb, pl, pw, ph, colour in object_parts(o):
            rows.append((o.x + c * dx - s * dy, o.y + s * dx + c * dy, zb + ph / 2, o.yaw, pl, pw, ph, *colour))
    if not rows:
        return np.zeros((0, 4, 3)), np.zeros((0, 3), np.uint8)
    a = np.array(rows)
    centre = world_to_ego(a[:, :2], ego)
    yaw = a[:, 3] - ego[2]
    cy, sy = np.cos(yaw), np.sin(yaw)
    dx = np.array([1, 1, -1, -1, 1, 1, -1, -1]) * 0.5
    dy = np.array([1, -1, -1, 1, 1, -1, -1, 1]) * 0.5
    dz = np.array([-1, -1, -1, -1, 1, 1, 1, 1]) * 0.5
    lx, ly = a[:, 4:5] * dx, a[:, 5:6] * dy
    corners = np.stack(
        [
            centre[:, :1] + cy[:, None] * lx - sy[:, None] * ly,
            centre[:, 1:2] + sy[:, None] * lx + cy[:, None] * ly,
            a[:, 2:3] + a[:, 6:7] * dz,
        ],
        axis=2,
    )  # (P, 8, 3)
    faces = corners[:, _FACE_IDX]  # (P, 5, 4, 3)
    nx, ny, nz = _FACE_N[:, 0], _FACE_N[:, 1], _FACE_N[:, 2]
    normals = np.stack(
        [cy[:, None] * nx - sy[:, None] * ny, sy[:, None] * nx + cy[:, None] * ny, np.broadcast_to(nz, (len(a), 5))],
        axis=2,
    )  # (P, 5, 3)
    to_face = faces.mean(2) - np.asarray(cam.translation)
    visible = (normals * to_face).sum(-1) < 0  # back faces culled
    shade = 0.5 + 0.5 * np.maximum(0.0, normals @ sun_ego) + 0.08 * nz
    colours = np.clip(a[:, None, 7:10] * shade[..., None], 0, 255).astype(np.uint8)
    polys = faces[visible]
    return cam.ego_to_cam(polys), colours[visible]


def render(cam: Camera, ego: np.ndarray, static: StaticScene, objects: list[Obj], supersample: int = 1) -> Image.Image:
    """Render what ``cam`` on the ego at rear-axle pose ``ego`` = (x, y, yaw) sees, as a PIL RGB image."""
    if supersample > 1:
        k = cam.K.copy()
        k[:2] *= supersample
        big = Camera(cam.channel, cam.width * supersample, cam.height * supersample, k, cam.rotation, cam.translation)
        return render(big, ego, static, objects).resize((cam.width, cam.height), Image.BOX)
    img = _background(cam.width, cam.height, float(cam.K[1, 2])).copy()
    draw = ImageDraw.Draw(img)
    # Ground: all quads in the ego frame at once (shared by the cameras of a frame), culled far away, drawn in layer
    # order.
    q3, ground_colours, blds = static.in_ego_frame(ego)
    _draw_polys(draw, cam, cam.ego_to_cam(q3), ground_colours)
    # Objects far to near.
    cam_pos = np.asarray(cam.translation)
    c, s = math.cos(ego[2]), math.sin(ego[2])
    sun_ego = np.array([c * SUN[0] + s * SUN[1], -s * SUN[0] + c * SUN[1], SUN[2]])
    objs = list(static.buildings) + list(objects)
    if objs:
        p = np.concatenate([blds, world_to_ego(np.array([(o.x, o.y) for o in objects]).reshape(-1, 2), ego)])
        # In front of the camera (depth beyond minus the object's size), all objects at once; a depth within 1e-6 m
        # of the limit is decided point by point as before (a batched product may round its last bit otherwise).
        depth = cam.ego_to_cam(np.c_[p, np.zeros(len(p))])[:, 2]
        p_list, cp0, cp1 = p.tolist(), float(cam_pos[0]), float(cam_pos[1])
    items = []
    for i, o in enumerate(objs):
        px, py = p_list[i]
        d = math.hypot(px - cp0, py - cp1)
        if d >= FAR:
            continue
        limit = -max(o.length, o.width)
        z = depth[i] if abs(depth[i] - limit) > 1e-6 else cam.ego_to_cam(np.array([px, py, 0.0]))[2]
        if z > limit:
            items.append((d, o))
    items.sort(key=lambda it: -it[0])
    polys, cols = _object_polys([o for _, o in items], ego, cam, sun_ego)
    _draw_polys(draw, cam, polys, cols)
    return img
