"""Per-frame statistics of a simulated scene, to tune the world's mix against the paper's appendix tables.

The labels themselves are built downstream (``build_data``, from the written datasets); these are *proxies* with
the same intent, computed from the simulation directly:

* command of a key frame (nuScenes rule: lateral offset of the ego at the horizon >= 2 m right / <= -2 m left,
  ``stop`` if the ego moves less than ``STOP_M`` over the horizon, else straight);
* key objects: actors visible in the front camera(s) within ``KEY_RANGE_M`` that are in or near the ego corridor
  (|lateral| < ``KEY_LATERAL_M[source]``) or are vulnerable road users (pedestrian, bicycle, motorcycle) within
  ``VRU_LATERAL_M``.
"""

from __future__ import annotations

import numpy as np

from autodrive_p3.world.camera import Camera, project_box, world_to_ego
from autodrive_p3.world.ego import relative_poses
from autodrive_p3.world.sim import KEYFRAME_EVERY, SimLog

STOP_M = 1.0
KEY_RANGE_M = 35.0
KEY_LATERAL_M = {"nuscenes": 2.5, "navsim": 5.5}  # any class this close to the ego's axis (NAVSIM: the paper's
# position table is dominated by "near left / right" objects, so its proxy includes the adjacent lanes)
VRU_LATERAL_M = 6.0  # vulnerable road users on or near the road
VRU = ("pedestrian", "bicycle", "motorcycle")


def frame_command(log: SimLog, k: int, horizon: int) -> str:
    """Command of step ``k`` from the ego's rear-axle pose ``horizon`` key frames later."""
    end = min(k + horizon * KEYFRAME_EVERY, len(log.t) - 1)
    rel = relative_poses(log.ego_rear[k], log.ego_rear[end][None])[0]
    if np.hypot(rel[0], rel[1]) < STOP_M:
        return "stop"
    lateral_right = -rel[1]
    return "right" if lateral_right >= 2.0 else "left" if lateral_right <= -2.0 else "straight"


def key_objects(log: SimLog, k: int, cams: list[Camera], lateral: float) -> int:
    """How many actors at step ``k`` would count as key objects (proxy rule above)."""
    ego = log.ego_rear[k]
    rel = world_to_ego(log.pose[k, 1:, :2], ego)
    n = 0
    for j in np.flatnonzero((np.hypot(rel[:, 0], rel[:, 1]) < KEY_RANGE_M) & (rel[:, 0] > 0)):
        a = j + 1
        if not (abs(rel[j, 1]) < lateral or (log.cls[a] in VRU and abs(rel[j, 1]) < VRU_LATERAL_M)):
            continue
        box = (*log.pose[k, a], *log.dims[a])
        if any(project_box(cam, ego, box) is not None for cam in cams):
            n += 1
    return n


def scene_stats(log: SimLog, cams: list[Camera], source: str) -> dict[str, list]:
    """Commands and key-object counts of every key frame with enough past and future frames (P3 sample rules:
    nuScenes 6 past + 6 future key frames, NAVSIM 3 past + 8 future)."""
    history, horizon = {"nuscenes": (6, 6), "navsim": (3, 8)}[source]
    keys = log.keyframes
    usable = keys[history : len(keys) - horizon]
    return {
        "commands": [frame_command(log, int(k), horizon) for k in usable],
        "key_objects": [key_objects(log, int(k), cams, KEY_LATERAL_M[source]) for k in usable],
    }


def summarise(prefix: str, stats: list[dict[str, list]]) -> dict[str, float]:
    """Share of each command and mean key objects per frame over scenes."""
    commands = [c for s in stats for c in s["commands"]]
    kos = [n for s in stats for n in s["key_objects"]]
    out = {f"{prefix}_command_{c}": float(np.mean([x == c for x in commands])) if commands else 0.0
           for c in ("left", "right", "stop", "straight")}  # fmt: skip
    out[f"{prefix}_key_objects_per_frame"] = float(np.mean(kos)) if kos else 0.0
    out[f"{prefix}_usable_frames"] = float(len(commands))
    return out
