"""Write simulated scenes as a nuScenes dataroot the official ``nuscenes-devkit`` loads.

Layout (``<root>`` = ``data/world/nuscenes``)::

    <root>/<version>/{attribute,calibrated_sensor,category,ego_pose,instance,log,map,sample,sample_annotation,
                      sample_data,scene,sensor,visibility}.json
    <root>/samples/CAM_FRONT/<logfile>__CAM_FRONT__<timestamp>.jpg
    <root>/samples/LIDAR_TOP/<logfile>__LIDAR_TOP__<timestamp>.pcd.bin     (a sparse cloud: ground ring + boxes)
    <root>/maps/<token>.png                                                 (a small drivable-area mask)
    <root>/can_bus/scene-XXXX_{pose,steeranglefeedback,vehicle_monitor,ms_imu,meta,route}.json

What differs from real nuScenes, by design: only CAM_FRONT and LIDAR_TOP exist (no other cameras, radars or
sweeps: key frames only, 2 Hz); one log per scene, all in ``boston-seaport`` (right-hand traffic like the
simulator); CAN ``zoesensors`` / ``zoe_veh_info`` are absent. Everything else follows the devkit schema:
LIDAR_TOP is mounted yawed -90 deg at (0.94, 0, 1.84) m, annotations are global box centres with size
``[w, l, h]``, visibility tokens "1".."4" come from an angular occlusion estimate seen from the lidar, and scene
names are real names from the devkit's split lists, so ``create_splits_scenes`` assigns train / val.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path as FsPath
from typing import Any

import numpy as np
from PIL import Image

from autodrive_p3.frames import yaw_quaternion
from autodrive_p3.world.agents import NUSCENES_CATEGORY
from autodrive_p3.world.camera import NUSCENES_LIDAR, nuscenes_front, world_to_ego
from autodrive_p3.world.render import render
from autodrive_p3.world.scenario import Scene
from autodrive_p3.world.sim import DT, SimLog, objects_at, static_of

TABLES = (
    "attribute", "calibrated_sensor", "category", "ego_pose", "instance", "log", "map", "sample",
    "sample_annotation", "sample_data", "scene", "sensor", "visibility",
)  # fmt: skip
CATEGORIES = (
    "human.pedestrian.adult", "human.pedestrian.child", "human.pedestrian.wheelchair", "human.pedestrian.stroller",
    "human.pedestrian.personal_mobility", "human.pedestrian.police_officer", "human.pedestrian.construction_worker",
    "animal", "vehicle.car", "vehicle.motorcycle", "vehicle.bicycle", "vehicle.bus.bendy", "vehicle.bus.rigid",
    "vehicle.truck", "vehicle.construction", "vehicle.emergency.ambulance", "vehicle.emergency.police",
    "vehicle.trailer", "movable_object.barrier", "movable_object.trafficcone", "movable_object.pushable_pullable",
    "movable_object.debris", "static_object.bicycle_rack",
)  # fmt: skip
ATTRIBUTES = (
    "vehicle.moving", "vehicle.stopped", "vehicle.parked", "cycle.with_rider", "cycle.without_rider",
    "pedestrian.sitting_lying_down", "pedestrian.standing", "pedestrian.moving",
)  # fmt: skip
VISIBILITY = (("1", "v0-40"), ("2", "v40-60"), ("3", "v60-80"), ("4", "v80-100"))
LOCATION = "boston-seaport"
ANNOTATION_RADIUS = 60.0  # m around the lidar
BASE_US = 1_531_000_000_000_000  # first scene start (2018-07, like the real data)
# Scenes the devkit's CAN bus API refuses (no CAN data) or warns about: used only after every other name.
CAN_AVOID = {
    161,
    162,
    163,
    164,
    165,
    166,
    167,
    168,
    170,
    171,
    172,
    173,
    174,
    175,
    176,
    309,
    310,
    311,
    312,
    313,
    314,
    419,
}


def token(*parts: Any) -> str:
    """A deterministic 32-hex nuScenes-style token.

    >>> token("scene", 1) == token("scene", 1) != token("scene", 2)
    True
    """
    return hashlib.md5("/".join(str(p) for p in parts).encode()).hexdigest()


def scene_names(n_train: int, n_test: int) -> tuple[list[str], list[str]]:
    """Real scene names: the first ``n_train`` of the devkit's ``train`` list, ``n_test`` of ``val``."""
    from nuscenes.utils.splits import create_splits_scenes

    splits = create_splits_scenes(verbose=False)

    def pick(names: list[str], n: int, which: str) -> list[str]:
        ordered = [s for s in names if int(s[-4:]) not in CAN_AVOID] + [s for s in names if int(s[-4:]) in CAN_AVOID]
        if n > len(ordered):
            raise ValueError(f"world.nuscenes: {n} {which} scenes requested, the devkit lists {len(ordered)}")
        return ordered[:n]

    return pick(splits["train"], n_train, "train"), pick(splits["val"], n_test, "val")


def static_tables(seed: int) -> dict[str, list[dict]]:
    """Tables that do not depend on the scenes."""
    return {
        "category": [
            {"token": token(seed, "category", n), "name": n, "description": n, "index": i}
            for i, n in enumerate(CATEGORIES)
        ],
        "attribute": [{"token": token(seed, "attribute", n), "name": n, "description": n} for n in ATTRIBUTES],
        "visibility": [
            {"token": t, "level": lvl, "description": f"visibility of whole object is {lvl}"} for t, lvl in VISIBILITY
        ],  # fmt: skip
        "sensor": [
            {"token": token(seed, "sensor", "CAM_FRONT"), "channel": "CAM_FRONT", "modality": "camera"},
            {"token": token(seed, "sensor", "LIDAR_TOP"), "channel": "LIDAR_TOP", "modality": "lidar"},
        ],
    }


def visibility_fraction(centres: np.ndarray, dims: np.ndarray, yaws: np.ndarray, rays: int = 9) -> np.ndarray:
    """Share of each box's angular extent (seen from the origin) not hidden by a nearer box; float[N] in [0, 1].

    ``centres`` float[N, 2] in the sensor's frame, ``dims`` float[N, 2] (length, width), ``yaws`` float[N].
    """
    n = len(centres)
    if n == 0:
        return np.zeros(0)
    dx = np.array([1, 1, -1, -1]) * 0.5
    dy = np.array([1, -1, -1, 1]) * 0.5
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    cx = centres[:, :1] + c * dims[:, :1] * dx - s * dims[:, 1:2] * dy
    cy = centres[:, 1:2] + s * dims[:, :1] * dx + c * dims[:, 1:2] * dy
    mid = np.arctan2(centres[:, 1], centres[:, 0])
    ang = (np.arctan2(cy, cx) - mid[:, None] + np.pi) % (2 * np.pi) - np.pi
    lo, hi = mid + ang.min(1), mid + ang.max(1)
    rng_ = np.hypot(cx, cy).min(1)
    t = (np.arange(rays) + 0.5) / rays
    samples = lo[:, None] + (hi - lo)[:, None] * t[None]  # (N, R)
    rel = (samples[:, :, None] - mid[None, None, :] + np.pi) % (2 * np.pi) - np.pi  # (N, R, N)
    inside = (rel >= (lo - mid)[None, None]) & (rel <= (hi - mid)[None, None])
    nearer = rng_[None, :] < rng_[:, None]  # (N, N): j nearer than i
    hidden = (inside & nearer[:, None, :]).any(2)
    return 1.0 - hidden.mean(1)


def _vis_token(frac: float) -> str:
    return "1" if frac < 0.4 else "2" if frac < 0.6 else "3" if frac < 0.8 else "4"


def _attribute(cls: str, behaviour: str, speed: float) -> str:
    if cls == "pedestrian":
        return "pedestrian.moving" if speed > 0.2 else "pedestrian.standing"
    if cls in ("bicycle", "motorcycle"):
        return "cycle.with_rider"
    if behaviour == "parked":
        return "vehicle.parked"
    return "vehicle.moving" if speed > 0.2 else "vehicle.stopped"


def write_scene(
    root: FsPath, scene: Scene, log: SimLog, name: str, index: int, seed: int, width: int, height: int,
    supersample: int = 1, jpeg_quality: int = 90,
) -> dict[str, list[dict]]:  # fmt: skip
    """Render and write the blobs of one scene; return its table records (not yet written)."""
    cam = nuscenes_front(width, height)
    static = static_of(scene)
    t_scene = BASE_US + index * 3_600_000_000
    logfile = f"n015-2018-07-{1 + index % 28:02d}-{index % 24:02d}-00-00+0800"
    log_tok, scene_tok = token(seed, "log", name), token(seed, "scene", name)
    rec: dict[str, list[dict]] = {k: [] for k in TABLES}
    rec["log"].append({"token": log_tok, "logfile": logfile, "vehicle": "n015", "date_captured": logfile[5:15],
                       "location": LOCATION})  # fmt: skip
    cs = {
        "CAM_FRONT": {"token": token(seed, "cs", name, "CAM_FRONT"),
                      "sensor_token": token(seed, "sensor", "CAM_FRONT"),
                      "translation": list(cam.translation), "rotation": list(cam.rotation),
                      "camera_intrinsic": cam.K.tolist()},
        "LIDAR_TOP": {"token": token(seed, "cs", name, "LIDAR_TOP"),
                      "sensor_token": token(seed, "sensor", "LIDAR_TOP"),
                      **NUSCENES_LIDAR, "camera_intrinsic": []},
    }  # fmt: skip
    rec["calibrated_sensor"] += list(cs.values())
    keys = log.keyframes[: int(round(scene.duration_s / 0.5))]
    sample_toks = [token(seed, "sample", name, i) for i in range(len(keys))]
    lidar_xy = np.asarray(NUSCENES_LIDAR["translation"][:2])
    ann_of: dict[int, list[dict]] = {}
    (root / "samples" / "CAM_FRONT").mkdir(parents=True, exist_ok=True)
    (root / "samples" / "LIDAR_TOP").mkdir(parents=True, exist_ok=True)
    for i, k in enumerate(keys):
        ts = t_scene + int(round(log.t[k] * 1e6))
        ego = log.ego_rear[k]
        rec["sample"].append({"token": sample_toks[i], "timestamp": ts, "scene_token": scene_tok,
                              "prev": sample_toks[i - 1] if i else "",
                              "next": sample_toks[i + 1] if i + 1 < len(keys) else ""})  # fmt: skip
        for ch in ("CAM_FRONT", "LIDAR_TOP"):
            ep = token(seed, "ego_pose", name, ch, i)
            rec["ego_pose"].append({"token": ep, "timestamp": ts, "translation": [float(ego[0]), float(ego[1]), 0.0],
                                    "rotation": yaw_quaternion(float(ego[2]))})  # fmt: skip
            ext = "jpg" if ch == "CAM_FRONT" else "pcd.bin"
            fname = f"samples/{ch}/{logfile}__{ch}__{ts}.{ext}"
            rec["sample_data"].append({
                "token": token(seed, "sd", name, ch, i), "sample_token": sample_toks[i], "ego_pose_token": ep,
                "calibrated_sensor_token": cs[ch]["token"], "filename": fname, "fileformat": ext.split(".")[0],
                "width": width if ch == "CAM_FRONT" else 0, "height": height if ch == "CAM_FRONT" else 0,
                "timestamp": ts, "is_key_frame": True,
                "prev": token(seed, "sd", name, ch, i - 1) if i else "",
                "next": token(seed, "sd", name, ch, i + 1) if i + 1 < len(keys) else "",
            })  # fmt: skip
        img = render(cam, ego, static, objects_at(scene, log, k), supersample)
        img.save(root / f"samples/CAM_FRONT/{logfile}__CAM_FRONT__{ts}.jpg", quality=jpeg_quality)
        # Annotations: every actor within range of the lidar, with a visibility from angular occlusion.
        centres = world_to_ego(log.pose[k, 1:, :2], ego) - lidar_xy
        dist = np.hypot(centres[:, 0], centres[:, 1])
        yaws = log.pose[k, 1:, 2] - ego[2]
        vis = visibility_fraction(centres, log.dims[1:, :2], yaws)
        pts = []
        for j in np.flatnonzero(dist < ANNOTATION_RADIUS):
            a = j + 1
            length, width_, height_ = log.dims[a]
            speed = float(np.hypot(*log.vel[k, a]))
            n_pts = int(round(vis[j] * 3000.0 * length * height_ / max(dist[j], 2.0) ** 2))
            ann_of.setdefault(a, []).append({
                "token": token(seed, "ann", name, log.ids[a], i), "sample_token": sample_toks[i],
                "instance_token": token(seed, "instance", name, log.ids[a]),
                "visibility_token": _vis_token(float(vis[j])),
                "attribute_tokens": [token(seed, "attribute", _attribute(log.cls[a], log.behaviour[a], speed))],
                "translation": [round(float(log.pose[k, a, 0]), 4), round(float(log.pose[k, a, 1]), 4),
                                round(float(height_) / 2, 4)],
                "size": [float(width_), float(length), float(height_)],
                "rotation": yaw_quaternion(float(log.pose[k, a, 2])),
                "num_lidar_pts": n_pts, "num_radar_pts": 0,
            })  # fmt: skip
            pts.append(np.c_[centres[j][None], [[height_ / 2 - NUSCENES_LIDAR["translation"][2]]]])
        _write_pcd(root / f"samples/LIDAR_TOP/{logfile}__LIDAR_TOP__{ts}.pcd.bin", pts)
    for a, anns in ann_of.items():
        for i, ann in enumerate(anns):
            ann["prev"] = anns[i - 1]["token"] if i else ""
            ann["next"] = anns[i + 1]["token"] if i + 1 < len(anns) else ""
        rec["sample_annotation"] += anns
        rec["instance"].append({
            "token": anns[0]["instance_token"],
            "category_token": token(seed, "category", NUSCENES_CATEGORY[log.cls[a]]),
            "nbr_annotations": len(anns), "first_annotation_token": anns[0]["token"],
            "last_annotation_token": anns[-1]["token"],
        })  # fmt: skip
    rec["scene"].append({
        "token": scene_tok, "name": name, "log_token": log_tok, "nbr_samples": len(keys),
        "first_sample_token": sample_toks[0], "last_sample_token": sample_toks[-1],
        "description": f"synthetic, {scene.cause.replace('_', ' ')}, ego intention {scene.intention}",
    })  # fmt: skip
    write_can_bus(root / "can_bus", name, log, t_scene, scene)
    return rec


def _write_pcd(path: FsPath, box_points: list[np.ndarray]) -> None:
    """A sparse LIDAR_TOP cloud float32[N, 5] (x, y, z, intensity, ring): a ground ring plus box centres."""
    a = np.linspace(0, 2 * np.pi, 180, endpoint=False)
    ring = np.stack([8 * np.cos(a), 8 * np.sin(a), np.full_like(a, -1.84), np.full_like(a, 10.0), np.zeros_like(a)], 1)
    # Box centres are in the ego frame minus the lidar offset; the lidar frame is yawed -90 deg: (x, y) -> (-y, x).
    boxes = [np.array([-p[0, 1], p[0, 0], p[0, 2], 50.0, 1.0]) for p in box_points]
    cloud = np.concatenate([ring, np.array(boxes).reshape(-1, 5)]).astype(np.float32)
    path.write_bytes(cloud.tobytes())


def write_can_bus(can_dir: FsPath, name: str, log: SimLog, t_scene: int, scene: Scene) -> None:
    """CAN bus expansion files of one scene: pose (50 Hz), steeranglefeedback and ms_imu (100 Hz), vehicle_monitor
    (2 Hz), meta and route. ``steeranglefeedback.value`` is chosen so that ST-P3's curvature ``2 * value / 2.588``
    equals the path curvature."""
    can_dir.mkdir(parents=True, exist_ok=True)
    t_end = log.t[-1]

    def series(hz: float):
        t = np.arange(0.0, t_end + 1e-9, 1.0 / hz)
        yaw = np.interp(t, log.t, np.unwrap(log.ego_rear[:, 2]))
        x, y = np.interp(t, log.t, log.ego_rear[:, 0]), np.interp(t, log.t, log.ego_rear[:, 1])
        v, a = np.interp(t, log.t, log.ego_v), np.interp(t, log.t, log.ego_a)
        wz = np.interp(t, log.t, log.ego_yaw_rate)
        kappa = np.interp(t, log.t, np.tan(log.ego_steer)) / 2.588
        utime = (t_scene + np.round(t * 1e6)).astype(np.int64)
        return t, utime, x, y, yaw, v, a, wz, kappa

    def dump(msg: str, records) -> None:
        (can_dir / f"{name}_{msg}.json").write_text(json.dumps(records, separators=(",", ":")))

    _, ut, x, y, yaw, v, a, wz, _ = series(50.0)
    dump("pose", [
        {"utime": int(ut[i]), "pos": [round(float(x[i]), 4), round(float(y[i]), 4), 0.0],
         "orientation": yaw_quaternion(float(yaw[i])), "vel": [round(float(v[i]), 4), 0.0, 0.0],
         "accel": [round(float(a[i]), 4), round(float(v[i] * wz[i]), 4), 9.81],
         "rotation_rate": [0.0, 0.0, round(float(wz[i]), 5)]}
        for i in range(len(ut))
    ])  # fmt: skip
    _, ut, _, _, yaw, v, a, wz, kappa = series(100.0)
    dump("steeranglefeedback", [{"utime": int(ut[i]), "value": round(float(kappa[i] * 2.588 / 2), 6)}
                                for i in range(len(ut))])  # fmt: skip
    dump("ms_imu", [
        {"utime": int(ut[i]), "linear_accel": [round(float(a[i]), 4), round(float(v[i] * wz[i]), 4), 9.81],
         "q": yaw_quaternion(float(yaw[i])), "rotation_rate": [0.0, 0.0, round(float(wz[i]), 5)]}
        for i in range(len(ut))
    ])  # fmt: skip
    _, ut, _, _, _, v, a, wz, kappa = series(2.0)
    dump("vehicle_monitor", [
        {"utime": int(ut[i]), "vehicle_speed": round(float(v[i] * 3.6), 3),
         "steering": round(math.degrees(float(kappa[i] * 2.588 / 2)), 3), "steering_speed": 0.0,
         "yaw_rate": round(math.degrees(float(wz[i])), 3), "left_signal": 0, "right_signal": 0,
         "brake": int(a[i] < -0.5) * 20, "brake_switch": 1 + int(a[i] < -0.5), "throttle": int(a[i] > 0.1) * 40,
         "gear_position": 7, "available_distance": 120, "battery_level": 80, "odometer": 10_000,
         "rear_left_rpm": round(float(v[i] / 0.3 * 60 / (2 * math.pi)), 2),
         "rear_right_rpm": round(float(v[i] / 0.3 * 60 / (2 * math.pi)), 2)}
        for i in range(len(ut))
    ])  # fmt: skip
    route = scene.ego.path
    s = np.arange(0.0, route.length, 5.0)
    dump("route", [[round(float(p[0]), 3), round(float(p[1]), 3)] for p in route.pose(s)])
    n = {"pose": int(t_end * 50) + 1, "steeranglefeedback": int(t_end * 100) + 1, "ms_imu": int(t_end * 100) + 1,
         "vehicle_monitor": int(t_end * 2) + 1}  # fmt: skip
    dump("meta", {m: {"message_count": c, "message_freq": c / max(t_end, DT)} for m, c in n.items()})


def write_tables(root: FsPath, version: str, records: dict[str, list[dict]], seed: int) -> None:
    """The 13 JSON tables plus the map mask (one map record for the single location)."""
    out = root / version
    out.mkdir(parents=True, exist_ok=True)
    (root / "maps").mkdir(parents=True, exist_ok=True)
    map_tok = token(seed, "map", LOCATION)
    mask = np.zeros((64, 64), dtype=np.uint8)
    mask[24:40, :] = 255
    mask[:, 24:40] = 255
    Image.fromarray(mask).save(root / "maps" / f"{map_tok}.png")
    records = dict(records)
    records["map"] = [{"token": map_tok, "log_tokens": [r["token"] for r in records["log"]],
                       "category": "semantic_prior", "filename": f"maps/{map_tok}.png"}]  # fmt: skip
    for name in TABLES:
        (out / f"{name}.json").write_text(json.dumps(records[name], indent=0))
