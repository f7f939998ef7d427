"""Key objects: class mapping, 2D boxes, the "key" rule and each object's future action (paper appendix).

All geometry here is pure numpy on arrays the source builders (:mod:`.nuscenes`, :mod:`.navsim`) hand in, so the
rules are the same for both datasets and testable without any dataset on disk.

Pipeline per object (thresholds in ``params.yaml: build_data.keyobjects`` / ``build_data.action``):

1. **class** from the dataset category (:func:`p3_class`; categories outside the six classes are dropped);
2. **visibility** (nuScenes visibility level >= ``min_visibility``; NAVSIM has none) and **distance** from the ego
   origin <= ``max_distance_m``;
3. **in the image**: the projected 3D box (near-plane clipped, :func:`project_box`) clipped to the image has both
   sides >= ``min_box_px`` in the stored frame's pixel space;
4. **key** (:func:`key_reason`), the first that holds of: ``corridor`` (the object's current or any future centre
   lies within ``corridor_half_width_m`` of the ego's own future path, extended ``corridor_ahead_m`` ahead, and is
   in front of the ego), ``approach`` (at some future step the object comes within ``approach_gap_m`` of the ego's
   position at that step, closer than it is now), ``vru`` (pedestrian, bicycle or motorcycle within
   ``vru_distance_m``). At most ``max_objects`` key objects, nearest first.

Action (:func:`object_action`) from the object's own future poses over 3 s, expressed in its current heading frame:
``stop`` if it moves less than ``stop_distance_m`` (scaled by the fraction of 3 s that is annotated); else ``left``
if it turns by >= ``turn_yaw_rad`` CCW or ends >= ``lateral_m`` to its left; ``right`` symmetrically; else
``straight``. Without any future pose the action comes from its velocity: ``stop`` below ``stop_distance_m / 3 s``,
else ``straight``.

Example:
    >>> rule = ActionRule(stop_distance_m=1.0, turn_yaw_rad=0.35, lateral_m=2.0)
    >>> object_action((0.0, 0.0, 0.0), [(5.0, 0.1, 0.0), (10.0, 0.2, 0.0)], rule, horizon_s=3.0, dt_s=1.5)
    'straight'
    >>> p3_class("vehicle.bus.rigid"), p3_class("movable_object.barrier")
    ('bus', None)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from autodrive_p3.config import ActionRule, CommandRule, KeyObjectRule
from autodrive_p3.frames import wrap_angle

# nuScenes category prefixes -> P3 classes (first match wins). Emergency cars count as cars, ambulances, trailers
# and construction vehicles as trucks; personal mobility and strollers as pedestrians. Everything else
# (animals, barriers, cones, debris, bicycle racks) is not a P3 class.
NUSCENES_CLASSES: tuple[tuple[str, str], ...] = (
    ("vehicle.car", "car"),
    ("vehicle.emergency.police", "car"),
    ("vehicle.emergency.ambulance", "truck"),
    ("vehicle.bus", "bus"),
    ("vehicle.truck", "truck"),
    ("vehicle.construction", "truck"),
    ("vehicle.trailer", "truck"),
    ("vehicle.bicycle", "bicycle"),
    ("vehicle.motorcycle", "motorcycle"),
    ("human.pedestrian", "pedestrian"),
)
VRU_CLASSES = ("pedestrian", "bicycle", "motorcycle")


def p3_class(category: str) -> str | None:
    """The P3 class of a nuScenes category name, or None if it is not one of the six classes."""
    for prefix, label in NUSCENES_CLASSES:
        if category == prefix or category.startswith(prefix + "."):
            return label
    return None


def object_action(
    pose0: Sequence[float],
    future: Sequence[Sequence[float]],
    rule: ActionRule,
    horizon_s: float = 3.0,
    dt_s: float = 0.5,
    speed: float = float("nan"),
) -> str:
    """Action of an object at ``pose0`` = (x, y, yaw) given its future poses (x, y, yaw), ``dt_s`` apart.

    Any common frame with CCW yaw works (global, NAVSIM ego). ``future`` may be shorter than the horizon (the object
    left the annotations); ``speed`` (m/s) decides when it is empty.

    >>> rule = ActionRule(1.0, 0.35, 2.0)
    >>> object_action((0, 0, 0), [(0.5, 0, 0)] * 6, rule)         # 0.5 m in 3 s
    'stop'
    >>> object_action((0, 0, 0), [(10, 3, 0.5)], rule, dt_s=3.0)  # ends 3 m to the left, turned 0.5 rad
    'left'
    >>> object_action((0, 0, 0), [], rule, speed=4.0)
    'straight'
    """
    fut = np.asarray(future, dtype=float).reshape(-1, 3)
    if len(fut) == 0:
        if np.isfinite(speed) and speed * horizon_s >= rule.stop_distance_m:
            return "straight"
        return "stop"
    x0, y0, yaw0 = (float(v) for v in pose0)
    n = min(len(fut), max(1, round(horizon_s / dt_s)))
    last = fut[n - 1]
    c, s = np.cos(yaw0), np.sin(yaw0)
    dx, dy = last[0] - x0, last[1] - y0
    lat = -s * dx + c * dy  # left of the object's current heading
    dyaw = float(wrap_angle(last[2] - yaw0))
    covered = min(1.0, n * dt_s / horizon_s)
    if np.hypot(dx, dy) < rule.stop_distance_m * covered:
        return "stop"
    if dyaw >= rule.turn_yaw_rad or lat >= rule.lateral_m:
        return "left"
    if dyaw <= -rule.turn_yaw_rad or lat <= -rule.lateral_m:
        return "right"
    return "straight"


# The 12 edges of a box given its 8 corners in the devkit's order (Box.corners(): 4 front, then 4 rear).
_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))


def project_box(corners_cam: np.ndarray, intrinsic: np.ndarray, near: float = 0.1) -> tuple[float, ...] | None:
    """Pixel extent (x1, y1, x2, y2) of a 3D box float[3, 8] in a camera frame (z forward), unclipped.

    Edges crossing the near plane are cut there, so a box partly behind the camera still gets the extent of its
    visible part; None if the whole box is behind the near plane.

    >>> k = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])
    >>> cube = np.array([[x, y, z] for z in (9.0, 11.0) for x in (-1.0, 1.0) for y in (-1.0, 1.0)]).T
    >>> [round(v, 1) for v in project_box(cube, k)]
    [38.9, 38.9, 61.1, 61.1]
    """
    from nuscenes.utils.geometry_utils import view_points  # lazy: importing the devkit costs ~2 s

    pts = np.asarray(corners_cam, dtype=float)
    z = pts[2]
    keep = [pts[:, i] for i in range(pts.shape[1]) if z[i] >= near]
    if pts.shape[1] == 8:
        for a, b in _EDGES:
            if (z[a] >= near) != (z[b] >= near):
                t = (near - z[a]) / (z[b] - z[a])
                keep.append(pts[:, a] + t * (pts[:, b] - pts[:, a]))
    if not keep:
        return None
    uv = view_points(np.asarray(keep).T, np.asarray(intrinsic, dtype=float), normalize=True)
    return float(uv[0].min()), float(uv[1].min()), float(uv[0].max()), float(uv[1].max())


def clip_box(box: Sequence[float], width: float, height: float) -> tuple[float, float, float, float] | None:
    """Clip (x1, y1, x2, y2) to [0, width] x [0, height]; None if nothing is left.

    >>> clip_box((-10, 5, 30, 300), 100, 50)
    (0.0, 5.0, 30.0, 50.0)
    """
    x1, y1, x2, y2 = (float(v) for v in box)
    x1, x2 = max(0.0, x1), min(float(width), x2)
    y1, y2 = max(0.0, y1), min(float(height), y2)
    if x2 <= x1 or y2 <= y1:
        return None
    return x1, y1, x2, y2


def _dist_to_polyline(p: np.ndarray, line: np.ndarray) -> float:
    a, b = line[:-1], line[1:]
    ab = b - a
    denom = np.maximum((ab * ab).sum(1), 1e-12)
    t = np.clip(((p - a) * ab).sum(1) / denom, 0.0, 1.0)
    proj = a + t[:, None] * ab
    return float(np.min(np.hypot(*(p - proj).T)))


def ego_corridor(ego_future: Sequence[Sequence[float]], ahead_m: float) -> np.ndarray:
    """float[T+2, 2] polyline in the answer frame: origin, the ego's future points, then ``ahead_m`` further on.

    The extension follows the last moving segment; for an ego that does not move it points straight ahead (+y).

    >>> ego_corridor([(0, 1), (0, 2)], 5.0).tolist()
    [[0.0, 0.0], [0.0, 1.0], [0.0, 2.0], [0.0, 7.0]]
    """
    pts = np.vstack([[0.0, 0.0], np.asarray(ego_future, dtype=float).reshape(-1, 2)])
    direction = np.array([0.0, 1.0])
    for i in range(len(pts) - 1, 0, -1):
        d = pts[i] - pts[i - 1]
        if np.hypot(*d) > 0.1:
            direction = d / np.hypot(*d)
            break
    return np.vstack([pts, pts[-1] + ahead_m * direction])


def key_reason(
    label: str,
    position: Sequence[float],
    future: Sequence[Sequence[float]],
    ego_future: Sequence[Sequence[float]],
    rule: KeyObjectRule,
) -> str | None:
    """Why an object is key ('corridor', 'approach', 'vru'), or None; positions in the answer frame (x right, y fwd).

    ``future`` are the object's own future centres at the ego future's time steps (may be shorter or empty).

    >>> rule = KeyObjectRule(50, 2, 4, 2.0, 10.0, 3.0, 10.0, 5)
    >>> key_reason("car", (0.5, 12.0), [], [(0, 2), (0, 4)], rule)        # right ahead, inside the corridor
    'corridor'
    >>> key_reason("car", (8.0, 12.0), [], [(0, 2), (0, 4)], rule) is None  # parked far to the right
    True
    """
    pos = np.asarray(position, dtype=float)[:2]
    fut = np.asarray(future, dtype=float).reshape(-1, 2)
    ego = np.asarray(ego_future, dtype=float).reshape(-1, 2)
    line = ego_corridor(ego, rule.corridor_ahead_m)
    for p in np.vstack([pos, fut]):
        if p[1] > 0 and _dist_to_polyline(p, line) <= rule.corridor_half_width_m:
            return "corridor"
    n = min(len(fut), len(ego))
    if n:
        gaps = np.hypot(*(fut[:n] - ego[:n]).T)
        if gaps.min() <= rule.approach_gap_m and gaps.min() < np.hypot(*pos):
            return "approach"
    if label in VRU_CLASSES and np.hypot(*pos) <= rule.vru_distance_m:
        return "vru"
    return None


def ego_command(future: Sequence[Sequence[float]], rule: CommandRule) -> str:
    """stop / right / left / straight from the last future point (x right, y forward), in that order.

    >>> rule = CommandRule(lateral_m=2.0, stop_distance_m=1.0)
    >>> [ego_command([(x, y)], rule) for x, y in [(0.2, 0.5), (2.0, 10), (-2.0, 10), (1.99, 10)]]
    ['stop', 'right', 'left', 'straight']
    """
    x, y = (float(v) for v in future[-1][:2])
    if np.hypot(x, y) < rule.stop_distance_m:
        return "stop"
    if x >= rule.lateral_m:
        return "right"
    if x <= -rule.lateral_m:
        return "left"
    return "straight"
