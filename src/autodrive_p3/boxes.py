"""Box geometry shared across layers: 2D IoU and one-to-one matching, and the corners of an oriented box.

Bottom layer (beside :mod:`autodrive_p3.types`): the CoT verification (``data.cot.verify``) and the detection
scores (``metrics.scores``) match boxes with the same assignment, so neither imports the other; the collision
rasteriser (``metrics.occupancy``), the PDM geometry (``metrics.navsim_geometry``) and the world's camera
(``world.camera``) take a box's footprint from :func:`box_corners`; both data builders (``data.nuscenes``,
``data.navsim``) project the 3D corners of :func:`box_corners_3d`.

2D boxes are axis-aligned ``[x1, y1, x2, y2]`` in continuous pixel coordinates of the model-input frame.

Example:
    >>> box_corners(0.0, 0.0, 0.0, 4.0, 2.0).tolist()   # heading +x: front-left, front-right, rear-right, rear-left
    [[2.0, 1.0], [2.0, -1.0], [-2.0, -1.0], [-2.0, 1.0]]
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np
from scipy.optimize import linear_sum_assignment

Box = Sequence[float]

DEFAULT_IOU_THRESHOLD = 0.5  # the authors' release and the usual detection convention

# Footprint corner order: front-left, front-right, rear-right, rear-left (a closed ring, clockwise seen from above
# for a CCW yaw frame). Signs along the heading (lon) and to its left (lat).
_LON = np.array([1.0, 1.0, -1.0, -1.0])
_LAT = np.array([1.0, -1.0, -1.0, 1.0])


def box_corners(x, y, yaw, length, width) -> np.ndarray:
    """float64 (..., 4, 2) footprint corners of oriented boxes (centre x, y; ``yaw`` CCW from +x, rad; ``length``
    along the heading, ``width`` across it, same unit as x, y); arguments broadcast. Order: FL, FR, RR, RL."""
    x, y, yaw, length, width = (np.asarray(v, dtype=np.float64) for v in (x, y, yaw, length, width))
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    hl, hw = (length / 2)[..., None] * _LON, (width / 2)[..., None] * _LAT
    return np.stack([x[..., None] + hl * c - hw * s, y[..., None] + hl * s + hw * c], axis=-1)


# The 8 corners of a 3D box in the nuScenes devkit's ``Box.corners()`` order: the 4 front corners, then the 4 rear,
# each as (left top, right top, right bottom, left bottom) seen from the front; half-extent signs along l, w, h.
_L3 = np.array([1.0, 1.0, 1.0, 1.0, -1.0, -1.0, -1.0, -1.0])
_W3 = np.array([1.0, -1.0, -1.0, 1.0, 1.0, -1.0, -1.0, 1.0])
_H3 = np.array([1.0, 1.0, -1.0, -1.0, 1.0, 1.0, -1.0, -1.0])


def box_corners_3d(center: Sequence[float], size_lwh: Sequence[float], rotation: float | np.ndarray) -> np.ndarray:
    """float64[3, 8] corners of a 3D box (centre x, y, z; length, width, height) in the devkit's corner order.

    ``rotation`` is a yaw about +z (rad, CCW from +x; NAVSIM's boxes) or a 3x3 rotation matrix (the devkit's
    quaternion, nuScenes' boxes); a yaw is applied in closed form, a matrix by one product, each exactly as the
    builders always did, so stored 2D boxes keep their bits.

    >>> box_corners_3d((0, 0, 1), (4, 2, 2), 0.0)[:, :4].tolist()   # the front face, x = +l/2
    [[2.0, 2.0, 2.0, 2.0], [1.0, -1.0, -1.0, 1.0], [2.0, 2.0, 0.0, 0.0]]
    >>> bool(np.allclose(box_corners_3d((1, 2, 0), (4, 2, 1), 0.3), box_corners_3d((1, 2, 0), (4, 2, 1),
    ...      np.array([[np.cos(0.3), -np.sin(0.3), 0], [np.sin(0.3), np.cos(0.3), 0], [0, 0, 1]]))))
    True
    """
    length, width, height = (float(v) for v in size_lwh)
    x, y, z = length / 2 * _L3, width / 2 * _W3, height / 2 * _H3
    if np.ndim(rotation) == 0:
        c, s = np.cos(rotation), np.sin(rotation)
        pts = np.vstack([c * x - s * y, s * x + c * y, z])
    else:
        pts = np.asarray(rotation, dtype=np.float64) @ np.vstack([x, y, z])
    return pts + np.asarray(center, dtype=np.float64).reshape(3, 1)


def iou_matrix(pred: Sequence[Box], gt: Sequence[Box]) -> np.ndarray:
    """float (P, G) IoU of axis-aligned boxes [x1, y1, x2, y2] (continuous coordinates); degenerate boxes -> 0.

    A degenerate box (x2 <= x1 or y2 <= y1) has zero clipped area and zero clipped overlap, hence IoU 0.

    >>> iou_matrix([(0, 0, 2, 2)], [(1, 0, 3, 2), (2, 0, 1, 2)]).round(4).tolist()
    [[0.3333, 0.0]]
    """
    p = np.asarray(pred, dtype=np.float64).reshape(-1, 4)
    g = np.asarray(gt, dtype=np.float64).reshape(-1, 4)
    wh = np.minimum(p[:, None, 2:], g[None, :, 2:]) - np.maximum(p[:, None, :2], g[None, :, :2])
    inter = np.prod(np.clip(wh, 0.0, None), axis=-1)
    area_p = np.prod(np.clip(p[:, 2:] - p[:, :2], 0.0, None), axis=-1)
    area_g = np.prod(np.clip(g[:, 2:] - g[:, :2], 0.0, None), axis=-1)
    union = area_p[:, None] + area_g[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def match(
    pred: Sequence[Box], gt: Sequence[Box], iou_threshold: float = DEFAULT_IOU_THRESHOLD
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True-positive pairs (pred index, gt index, IoU) of the Hungarian assignment on 1 - IoU."""
    if not len(pred) or not len(gt):
        empty = np.zeros(0, np.intp)
        return empty, empty, np.zeros(0)
    return _match(tuple(map(tuple, pred)), tuple(map(tuple, gt)), iou_threshold)


@lru_cache(maxsize=8192)
def _match(pred: tuple, gt: tuple, iou_threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # Cached: a P3 answer usually repeats its perception boxes in answer_prediction, so the perception and the
    # prediction rewards of one completion share the assignment. Returned arrays are read-only.
    iou = iou_matrix(pred, gt)
    rows, cols = linear_sum_assignment(1.0 - iou)
    vals = iou[rows, cols]
    keep = vals >= iou_threshold
    out = rows[keep], cols[keep], vals[keep]
    for a in out:
        a.flags.writeable = False
    return out
