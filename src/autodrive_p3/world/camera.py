"""Calibrated pinhole cameras on the ego: nuScenes CAM_FRONT and the NAVSIM CAM_L0 / CAM_F0 / CAM_R0 rig.

Frames: the *ego frame* is the rear axle on the ground, x forward, y left, z up (nuScenes ego_pose and NAVSIM
ego2global both use it). A camera frame is x right, y down, z forward (OpenCV, as nuScenes' and nuPlan's
intrinsics assume). ``rotation`` / ``translation`` are camera -> ego (nuScenes ``calibrated_sensor``).

Intrinsics scale with the resolution: the focal length is the real sensors' fraction of the width (nuScenes
1266/1600, nuPlan 1545/1920), so a small default image sees the same field of view as the real camera.

Example:
    >>> cam = nuscenes_front(448, 252)
    >>> uv, z = cam.project_ego(np.array([[21.7, 0.016, 1.51]]))   # 20 m in front of the lens, at its height
    >>> [round(float(v), 1) for v in uv[0]], round(float(z[0]), 2)
    ([224.0, 126.0], 20.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from autodrive_p3.boxes import box_corners as footprint
from autodrive_p3.frames import quaternion_matrix

# Camera axes (x right, y down, z forward) expressed in the ego frame for a camera looking straight ahead.
_CAM_TO_EGO_FORWARD = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
NUSCENES_FOCAL_FRACTION = 1266.4 / 1600.0
NUPLAN_FOCAL_FRACTION = 1545.0 / 1920.0
# Lidar mounts (sensor -> ego). nuScenes LIDAR_TOP is yawed -90 deg (x right, y forward), like the real car.
NUSCENES_LIDAR = {"translation": [0.943713, 0.0, 1.84023], "rotation": [math.sqrt(0.5), 0.0, 0.0, -math.sqrt(0.5)]}
NAVSIM_LIDAR = {"translation": [1.5, 0.0, 1.9], "rotation": [1.0, 0.0, 0.0, 0.0]}


def matrix_quaternion(r: np.ndarray) -> list[float]:
    """wxyz quaternion of a 3x3 rotation matrix (Shepperd's method, w >= 0).

    >>> [round(v, 4) for v in matrix_quaternion(np.eye(3))]
    [1.0, 0.0, 0.0, 0.0]
    """
    r = np.asarray(r, dtype=float)
    tr = np.trace(r)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q = q / np.linalg.norm(q)
    return [float(v) for v in (q if q[0] >= 0 else -q)]


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: ``K`` float[3, 3], camera -> ego ``rotation`` (wxyz) and ``translation`` (m)."""

    channel: str
    width: int
    height: int
    K: np.ndarray
    rotation: tuple[float, float, float, float]
    translation: tuple[float, float, float]

    @cached_property
    def r_ego_cam(self) -> np.ndarray:  # cached: a renderer asks for it per polygon batch, per object
        return quaternion_matrix(self.rotation)

    @cached_property
    def _t(self) -> np.ndarray:
        return np.asarray(self.translation, float)

    def ego_to_cam(self, pts: np.ndarray) -> np.ndarray:
        """float[..., 3] ego-frame points -> camera frame."""
        return (np.asarray(pts, float) - self._t) @ self.r_ego_cam

    def project_ego(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels float[N, 2] and depth float[N] of ego-frame points (depth <= 0: behind the camera)."""
        c = self.ego_to_cam(pts)
        z = c[..., 2]
        zz = np.where(np.abs(z) < 1e-6, 1e-6, z)
        uv = (c @ self.K.T)[..., :2] / zz[..., None]
        return uv, z


def _camera(channel: str, width: int, height: int, focal_fraction: float, yaw: float, translation) -> Camera:
    f = focal_fraction * width
    k = np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])
    c, s = math.cos(yaw), math.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    q = matrix_quaternion(rz @ _CAM_TO_EGO_FORWARD)
    return Camera(channel, width, height, k, tuple(q), tuple(float(v) for v in translation))


def nuscenes_front(width: int, height: int) -> Camera:
    """CAM_FRONT as mounted on the nuScenes car (about 1.70 m ahead of the rear axle, 1.51 m up)."""
    return _camera("CAM_FRONT", width, height, NUSCENES_FOCAL_FRACTION, 0.0, (1.70, 0.016, 1.51))


def navsim_rig(width: int, height: int) -> dict[str, Camera]:
    """The three front cameras NAVSIM agents use; L0 / R0 look 55 deg to the left / right."""
    return {
        "CAM_L0": _camera("CAM_L0", width, height, NUPLAN_FOCAL_FRACTION, math.radians(55), (1.65, 0.55, 1.75)),
        "CAM_F0": _camera("CAM_F0", width, height, NUPLAN_FOCAL_FRACTION, 0.0, (1.95, 0.0, 1.75)),
        "CAM_R0": _camera("CAM_R0", width, height, NUPLAN_FOCAL_FRACTION, math.radians(-55), (1.65, -0.55, 1.75)),
    }


def world_to_ego(pts: np.ndarray, ego: np.ndarray) -> np.ndarray:
    """float[..., 2|3] global points -> ego frame of rear-axle pose ``ego`` = (x, y, yaw); z unchanged."""
    p = np.asarray(pts, float)
    c, s = math.cos(ego[2]), math.sin(ego[2])
    dx, dy = p[..., 0] - ego[0], p[..., 1] - ego[1]
    out = p.copy()
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy
    return out


def box_corners(x: float, y: float, z: float, yaw: float, length: float, width: float, height: float) -> np.ndarray:
    """float[8, 3] corners of a box with centre (x, y, z); bottom four first, each four in the footprint order of
    :func:`autodrive_p3.boxes.box_corners` (front-left, front-right, rear-right, rear-left)."""
    xy = np.tile(footprint(x, y, yaw, length, width), (2, 1))
    dz = np.array([-1, -1, -1, -1, 1, 1, 1, 1]) * height / 2
    return np.column_stack([xy, z + dz])


def project_box(cam: Camera, ego: np.ndarray, box: tuple) -> tuple[float, float, float, float] | None:
    """2D box (x1, y1, x2, y2) in pixels of a 3D box (cx, cy, yaw, length, width, height) on the ground.

    All eight corners must be in front of the camera; the box is clipped to the image; None if it leaves it.
    """
    cx, cy, yaw, length, width, height = box
    corners = box_corners(cx, cy, height / 2, yaw, length, width, height)
    uv, z = cam.project_ego(world_to_ego(corners, ego))
    if np.any(z <= 0.1):
        return None
    x1, y1 = np.clip(uv.min(0), 0, [cam.width, cam.height])
    x2, y2 = np.clip(uv.max(0), 0, [cam.width, cam.height])
    if x2 - x1 < 1 or y2 - y1 < 1:
        return None
    return float(x1), float(y1), float(x2), float(y2)
