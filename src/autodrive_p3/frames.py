"""The one module that converts between coordinate frames.

Frames used in the project:

* **answer frame** (prompt and model output, the paper's): x right, y forward, metres, origin at the current pose.
  For nuScenes this *is* the current LIDAR_TOP frame (LIDAR_TOP is mounted rotated -90 deg about z, so its x
  points right and its y forward); the ST-P3 GT is the future LIDAR_TOP origins expressed in it.
* **NAVSIM ego frame**: x forward, y left, origin at the rear axle (navsim ``Trajectory.poses``).
* **global**: the dataset's world frame (nuScenes ego_pose / NAVSIM ego2global), x east-ish, yaw CCW.

Headings are radians, 0 = facing +forward, CCW positive; the rotation between the answer and NAVSIM ego frames
leaves them unchanged.

Example:
    >>> import numpy as np
    >>> navsim_to_answer(np.array([[10.0, 2.0]]))   # 10 m ahead, 2 m to the left
    array([[-2., 10.]])
    >>> answer_to_navsim(navsim_to_answer(np.array([[10.0, 2.0]])))
    array([[10.,  2.]])
"""

from __future__ import annotations

import math

import numpy as np


def navsim_to_answer(points: np.ndarray) -> np.ndarray:
    """float[..., 2|3] (x fwd, y left[, heading]) -> (x right, y fwd[, heading])."""
    p = np.asarray(points, dtype=float)
    out = p.copy()
    out[..., 0] = -p[..., 1]
    out[..., 1] = p[..., 0]
    return out


def answer_to_navsim(points: np.ndarray) -> np.ndarray:
    """float[..., 2|3] (x right, y fwd[, heading]) -> (x fwd, y left[, heading])."""
    p = np.asarray(points, dtype=float)
    out = p.copy()
    out[..., 0] = p[..., 1]
    out[..., 1] = -p[..., 0]
    return out


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap radians to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def se2_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    """3x3 homogeneous transform of a pose (local -> parent)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def global_to_local(points: np.ndarray, origin: tuple[float, float, float]) -> np.ndarray:
    """Express global float[N, 2|3] (x, y[, yaw]) in the frame of pose ``origin`` = (x, y, yaw)."""
    p = np.asarray(points, dtype=float)
    ox, oy, oyaw = origin
    c, s = np.cos(oyaw), np.sin(oyaw)
    dx, dy = p[..., 0] - ox, p[..., 1] - oy
    out = p.copy()
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy
    if p.shape[-1] > 2:
        out[..., 2] = wrap_angle(p[..., 2] - oyaw)
    return out


def local_to_global(points: np.ndarray, origin: tuple[float, float, float]) -> np.ndarray:
    """Inverse of :func:`global_to_local`."""
    p = np.asarray(points, dtype=float)
    ox, oy, oyaw = origin
    c, s = np.cos(oyaw), np.sin(oyaw)
    out = p.copy()
    out[..., 0] = c * p[..., 0] - s * p[..., 1] + ox
    out[..., 1] = s * p[..., 0] + c * p[..., 1] + oy
    if p.shape[-1] > 2:
        out[..., 2] = wrap_angle(p[..., 2] + oyaw)
    return out


def quaternion_yaw(q: tuple[float, float, float, float] | np.ndarray) -> float:
    """Yaw (rad) of a wxyz quaternion, rotation about z (the nuScenes / NAVSIM convention)."""
    w, x, y, z = (float(v) for v in q)
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def matrix_yaw(rot: np.ndarray) -> float:
    """Yaw (rad) of a 3x3 rotation matrix: the heading of its x axis in the xy plane.

    >>> round(matrix_yaw(quaternion_matrix(yaw_quaternion(0.5))), 12)
    0.5
    """
    return float(np.arctan2(rot[1, 0], rot[0, 0]))


def travel_headings(points: np.ndarray, min_step: float = 0.01) -> list[float]:
    """Heading (rad) at each answer-frame waypoint [x, y]: the direction of travel from the previous point (the
    origin for the first), 0 = forward (+y), CCW (towards -x) positive; a step shorter than ``min_step`` (m) keeps
    the previous heading (0 at the start).

    >>> [round(h, 4) for h in travel_headings(np.array([[1.0, 1.0], [0.0, 2.0], [0.0, 2.001]]))]
    [-0.7854, 0.7854, 0.7854]
    """
    headings, last, prev = [], np.zeros(2), 0.0
    for x, y in points:
        dx, dy = x - last[0], y - last[1]
        if math.hypot(dx, dy) >= min_step:
            prev = math.atan2(-dx, dy)
        headings.append(prev)
        last = np.array([x, y])
    return headings


def yaw_quaternion(yaw: float) -> list[float]:
    """wxyz quaternion of a pure rotation about z."""
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def quaternion_matrix(q: tuple[float, float, float, float] | np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a wxyz quaternion."""
    w, x, y, z = (float(v) for v in q)
    n = w * w + x * x + y * y + z * z
    s = 2.0 / n
    return np.array(
        [
            [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
            [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
            [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
        ]
    )


def transform_matrix(translation, rotation_wxyz, inverse: bool = False) -> np.ndarray:
    """4x4 homogeneous transform from a translation and a wxyz quaternion (child -> parent, or the inverse)."""
    r = quaternion_matrix(rotation_wxyz)
    t = np.asarray(translation, dtype=float)
    m = np.eye(4)
    if inverse:
        m[:3, :3] = r.T
        m[:3, 3] = -r.T @ t
    else:
        m[:3, :3] = r
        m[:3, 3] = t
    return m
