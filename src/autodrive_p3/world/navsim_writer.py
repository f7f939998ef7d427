"""Write simulated logs as NAVSIM / OpenScene ``navsim_logs`` + ``sensor_blobs``, and one metric case per token.

Layout (``<root>`` = ``data/world/navsim``; ``<split>`` is ``trainval`` or ``test`` like OpenScene)::

    <root>/navsim_logs/<split>/<log_name>.pkl          a list of frame dicts at 2 Hz (keys below)
    <root>/sensor_blobs/<split>/<log_name>/CAM_{L0,F0,R0}/<token>.jpg
    <root>/metric_cases/<split>.jsonl                  one ``p3-metric-case/1`` object per scene token

Frame dict keys follow OpenScene's meta data: token, frame_idx, timestamp (us), log_name, log_token, scene_name,
scene_token, map_location, roadblock_ids, vehicle_name, can_bus (18,), lidar_path, lidar2ego_translation,
lidar2ego_rotation, ego2global_translation, ego2global_rotation, ego_dynamic_state [vx, vy, ax, ay],
traffic_lights [(lane_connector_id, is_red)], driving_command one-hot (left, forward, right, unknown), cams,
sample_prev, sample_next, ego2global, lidar2ego, lidar2global (4x4), anns {gt_boxes (N, 7) [x, y, z, l, w, h,
yaw] ego frame, gt_names, gt_velocity_3d, instance_tokens, track_tokens}. Pickles hold only builtins and numpy
arrays (no numpy scalars), so a restricted unpickler can read them.

Differences from real OpenScene, by design: ``cams`` holds only CAM_L0, CAM_F0 and CAM_R0 (the channels NAVSIM
agents in this project use; L1, L2, R1, R2, B0 are absent); no lidar file exists behind ``lidar_path``; images
are ``width x height`` (default 480x270, a quarter of 1920x1080, with the intrinsics scaled, so the real crops
scale by the same factor); ``anns`` carries an extra ``gt_classes`` list with the fine class (car, bus, truck,
bicycle, motorcycle, pedestrian) that real logs do not have (``gt_names`` keeps nuPlan's coarse names).
A scene token is every frame with 3 history frames before it and 10 frames (5 s) after it.
"""

from __future__ import annotations

import hashlib
import json
import pickle
from pathlib import Path as FsPath

import numpy as np

from autodrive_p3.frames import quaternion_matrix, yaw_quaternion
from autodrive_p3.world.camera import NAVSIM_LIDAR, navsim_rig, world_to_ego
from autodrive_p3.world.ego import driving_command, idm_reference, relative_poses
from autodrive_p3.world.render import render
from autodrive_p3.world.roads import strip_polygon
from autodrive_p3.world.scenario import Scene
from autodrive_p3.world.sim import KEYFRAME_EVERY, SimLog, objects_at, static_of

NUPLAN_NAMES = {"car": "vehicle", "bus": "vehicle", "truck": "vehicle", "motorcycle": "vehicle",
                "bicycle": "bicycle", "pedestrian": "pedestrian"}  # fmt: skip
CASE_TYPES = {"vehicle": "VEHICLE", "bicycle": "BICYCLE", "pedestrian": "PEDESTRIAN"}
HISTORY_FRAMES, FUTURE_FRAMES = 4, 10  # navsim SceneFilter defaults: token = last history frame
ANNOTATION_RADIUS = 60.0
CASE_RADIUS = 100.0
BASE_US = 1_620_000_000_000_000  # 2021-05 (nuPlan's collection period)


def token16(*parts) -> str:
    """A deterministic 16-hex nuPlan-style token."""
    return hashlib.md5("/".join(str(p) for p in parts).encode()).hexdigest()[:16]


def log_name_of(index: int) -> str:
    """A nuPlan-style log name, e.g. ``2021.05.12.22.00.38_veh-35_00001_00002``."""
    date = f"2021.{5 + index // 500 % 6:02d}.{1 + index % 28:02d}.{index % 24:02d}.00.00"
    return f"{date}_veh-35_{index:05d}_{index + 1:05d}"


def _tf(r: np.ndarray, t) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = r, t
    return m


def token_frames(n_frames: int) -> range:
    """Indices of the frames that are scene tokens (3 frames before, 10 after)."""
    return range(HISTORY_FRAMES - 1, n_frames - FUTURE_FRAMES)


def write_log(root: FsPath, scene: Scene, log: SimLog, index: int, split: str, seed: int, width: int, height: int,
              supersample: int = 1, jpeg_quality: int = 90) -> tuple[list[dict], list[dict]]:  # fmt: skip
    """Render and write one log (pickle + camera blobs); return (frames, metric cases)."""
    name = log_name_of(index)
    rig = navsim_rig(width, height)
    static = static_of(scene)
    n_frames = int(round(scene.duration_s / 0.5))
    keys = log.keyframes[:n_frames]
    toks = [token16(seed, name, i) for i in range(n_frames)]
    r_l, t_l = quaternion_matrix(NAVSIM_LIDAR["rotation"]), np.array(NAVSIM_LIDAR["translation"])
    lidar2ego = _tf(r_l, t_l)
    route_rbs = list(dict.fromkeys(scene.map.lanes[lid].roadblock for lid in scene.route))
    connectors = [lid for lid, ln in scene.map.lanes.items() if ln.light is not None]
    frames = []
    for i, k in enumerate(keys):
        ego = log.ego_rear[k]
        q = yaw_quaternion(float(ego[2]))
        e2g = _tf(quaternion_matrix(q), [ego[0], ego[1], 0.0])
        v, a, wz = float(log.ego_v[k]), float(log.ego_a[k]), float(log.ego_yaw_rate[k])
        cams = {}
        for ch, cam in rig.items():
            rel = f"{name}/{ch}/{toks[i]}.jpg"
            path = root / "sensor_blobs" / split / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            render(cam, ego, static, objects_at(scene, log, k), supersample).save(path, quality=jpeg_quality)
            r_c = quaternion_matrix(cam.rotation)
            cams[ch] = {
                "data_path": rel,
                "sensor2lidar_rotation": r_l.T @ r_c,
                "sensor2lidar_translation": r_l.T @ (np.array(cam.translation) - t_l),
                "cam_intrinsic": cam.K.copy(),
                "distortion": np.zeros(5),
            }
        centres = world_to_ego(log.pose[k, 1:, :2], ego)
        near = np.flatnonzero(np.hypot(centres[:, 0], centres[:, 1]) < ANNOTATION_RADIUS)
        yaw_e = log.pose[k, 1 + near, 2] - ego[2]
        c, s = np.cos(-ego[2]), np.sin(-ego[2])
        vel = log.vel[k, 1 + near]
        dims = log.dims[1 + near]
        boxes = np.c_[centres[near], dims[:, 2] / 2, dims[:, 0], dims[:, 1], dims[:, 2], yaw_e].reshape(-1, 7)
        anns = {
            "gt_boxes": boxes,
            "gt_names": [NUPLAN_NAMES[log.cls[1 + j]] for j in near],
            "gt_classes": [log.cls[1 + j] for j in near],
            "gt_velocity_3d": np.c_[
                c * vel[:, 0] - s * vel[:, 1], s * vel[:, 0] + c * vel[:, 1], np.zeros(len(near))
            ].reshape(-1, 3),  # fmt: skip
            "instance_tokens": [token16(seed, name, "inst", log.ids[1 + j]) for j in near],
            "track_tokens": [token16(seed, name, "track", log.ids[1 + j]) for j in near],
        }
        can_bus = np.array([ego[0], ego[1], 0.0, *q, a, v * wz, 0.0, 0.0, 0.0, wz, v, 0.0, 0.0, 0.0, 0.0])
        frames.append({
            "token": toks[i], "frame_idx": i,
            "timestamp": BASE_US + index * 3_600_000_000 + int(round(log.t[k] * 1e6)),
            "log_name": name, "log_token": token16(seed, name, "log"), "scene_name": name,
            "scene_token": token16(seed, name, "scene"), "map_location": "us-ma-boston",
            "roadblock_ids": list(route_rbs), "vehicle_name": "veh-35", "can_bus": can_bus,
            "lidar_path": f"{name}/MergedPointCloud/{toks[i]}.pcd",
            "lidar2ego_translation": t_l.copy(), "lidar2ego_rotation": list(NAVSIM_LIDAR["rotation"]),
            "ego2global_translation": np.array([ego[0], ego[1], 0.0]), "ego2global_rotation": list(q),
            "ego_dynamic_state": [v, 0.0, a, v * wz],
            "traffic_lights": [(int(cid), log.lights[scene.map.lanes[cid].light][k] == "red") for cid in connectors],
            "driving_command": np.array(driving_command(scene.ego.path, float(log.ego_s[k]), ego), dtype=np.int64),
            "cams": cams, "sample_prev": toks[i - 1] if i else None,
            "sample_next": toks[i + 1] if i + 1 < n_frames else None,
            "ego2global": e2g, "lidar2ego": lidar2ego, "lidar2global": e2g @ lidar2ego, "anns": anns,
        })  # fmt: skip
    out = root / "navsim_logs" / split / f"{name}.pkl"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(pickle.dumps(frames, protocol=4))
    cases = [
        metric_case(scene, log, int(keys[i]), toks[i], name, frames[i]["timestamp"]) for i in token_frames(n_frames)
    ]
    return frames, cases


def _map_records(scene: Scene) -> list[dict]:
    m = scene.map
    recs = []
    for lid, lane in m.lanes.items():
        recs.append(
            {"id": lid, "layer": lane.layer, "polygon": strip_polygon(lane.path, lane.width / 2, -lane.width / 2)}
        )
    for rid, (layer, poly) in m.roadblocks.items():
        recs.append({"id": rid, "layer": layer, "polygon": poly})
    for aid, layer, poly in m.areas:
        recs.append({"id": aid, "layer": layer, "polygon": poly})
    return [{**r, "polygon": np.round(r["polygon"], 3).tolist()} for r in recs]


def metric_case(scene: Scene, log: SimLog, k: int, tok: str, log_name: str, timestamp_us: int) -> dict:
    """The ``p3-metric-case/1`` dict of the scene token at simulation step ``k``."""
    ego = log.ego_rear[k]
    v, a, wz = float(log.ego_v[k]), float(log.ego_a[k]), float(log.ego_yaw_rate[k])
    route_rbs = {scene.map.lanes[lid].roadblock for lid in scene.route}
    route_lanes = [lid for lid, ln in scene.map.lanes.items() if ln.roadblock in route_rbs]
    path = scene.ego.path
    s = np.r_[np.arange(0.0, path.length - 0.5, 1.0), path.length]  # 1 m apart, no near-duplicate last point
    centerline = np.round(path.pose(s), 4).tolist()
    objects = []
    steps = np.arange(51)
    kk = np.minimum(k + steps, len(log.t) - 1)
    dist0 = np.hypot(log.pose[k, 1:, 0] - ego[0], log.pose[k, 1:, 1] - ego[1])
    for j in np.flatnonzero(dist0 < CASE_RADIUS) + 1:
        states = np.c_[steps, log.pose[kk, j], log.vel[kk, j]]
        length, width, height = log.dims[j]
        objects.append({
            "track_token": token16(log_name, "track", log.ids[j]), "type": CASE_TYPES[NUPLAN_NAMES[log.cls[j]]],
            "length": float(length), "width": float(width), "height": float(height),
            "states": [[int(r[0]), *(round(float(x), 4) for x in r[1:])] for r in states],
        })  # fmt: skip
    red = []
    for lid in route_lanes:
        lane = scene.map.lanes[lid]
        if lane.light is not None:
            st = [int(t) for t in range(41) if log.lights[lane.light][min(k + t, len(log.t) - 1)] == "red"]
            if st:
                red.append({"lane_connector_id": lid, "steps": st})
    fut = [min(k + KEYFRAME_EVERY * i, len(log.t) - 1) for i in range(1, 9)]
    past = [k - KEYFRAME_EVERY * i for i in (3, 2, 1, 0)]
    return {
        "schema": "p3-metric-case/1", "token": tok, "log_name": log_name, "timestamp": timestamp_us / 1e6,
        "scene_type": "ORIGINAL",
        "ego": {"x": float(ego[0]), "y": float(ego[1]), "heading": float(ego[2]), "vx": v, "vy": 0.0, "ax": a,
                "ay": v * wz, "tire_angle": float(log.ego_steer[k]), "yaw_rate": wz},
        "map": _map_records(scene), "route_lane_ids": route_lanes, "centerline": centerline, "objects": objects,
        "red_lights": red,
        "pdm_reference": np.round(idm_reference(scene, log, k), 5).tolist(),
        "human_trajectory": np.round(relative_poses(ego, log.ego_rear[fut]), 5).tolist(),
        "past_human": [[round(float(log.t[p] - log.t[k]), 3), float(log.ego_rear[p, 0]), float(log.ego_rear[p, 1]),
                        float(log.ego_rear[p, 2]), float(log.ego_v[p]), 0.0, float(log.ego_a[p]),
                        float(log.ego_v[p] * log.ego_yaw_rate[p])] for p in past],
    }  # fmt: skip


def write_cases(path: FsPath, cases: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(c, separators=(",", ":")) + "\n" for c in cases))
