"""nuScenes (any nuScenes-format dataroot, through the official nuscenes-devkit) -> P3 samples + collision GT.

One sample per key frame that has 6 key frames before it and 6 after it in the same scene (3 s of history, 3 s of
future at 2 Hz). Everything geometric is in the **answer frame** = the current key frame's LIDAR_TOP frame
(x right, y forward), so the GT future equals the ST-P3 / UniAD GT: the future LIDAR_TOP origins expressed in the
current LIDAR_TOP frame (``T = inv(S_0) @ S_k``, ``S = ego_pose @ calibrated_sensor``). History = the 6 previous
LIDAR_TOP origins (t = -3.0 .. -0.5 s) in the same frame.

* **frames**: the CAM_FRONT images of the key frames t = -2.5 .. 0 s (6 frames, oldest first), resized to 448x252
  and written once per image as ``<frames_dir>/<sample_data token>.jpg`` (consecutive samples share frames).
* **speed**: ``vel[0]`` of the CAN bus ``pose`` message nearest the sample timestamp
  (``NuScenesCanBus.get_messages``). Fallback, when the dataroot has no ``can_bus/``, the scene is on the devkit's
  CAN blacklist, its name is not ``scene-NNNN`` or its pose file is missing or empty: the central difference of the
  LIDAR_TOP ego positions of the previous and next key frames (distance / time). The number of fallbacks is
  reported in the build stats.
* **command**: :func:`~autodrive_p3.data.keyobjects.ego_command` on the future.
* **key objects**: :mod:`autodrive_p3.data.keyobjects`; boxes in the 448x252 space of the last frame.
* **collision GT** (``occupancy.parquet`` rows, contract in HELPERS.md): all ``vehicle.*`` / ``human.*`` boxes of the
  6 future key frames in the current LIDAR_TOP frame, with ST-P3's ``seen`` flag.

Split: ``split`` is a devkit split name (``create_splits_scenes``: train, val, mini_train, mini_val, ...) or
``all``. The P3 ``split`` column is ``label`` (default :func:`default_label`: ``test`` for val/mini_val/test, as the
paper tests on nuScenes val, else ``train``).

Bad input: a missing or malformed table raises :class:`DatasetError` naming the JSON file; a missing or corrupt image
raises :class:`~autodrive_p3.data.images.ImageError` naming the jpg.
"""

from __future__ import annotations

import json
import multiprocessing
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from autodrive_p3.boxes import box_corners_3d
from autodrive_p3.data.common import Build, DatasetError, Rules, field_of, file_token, finite_vector, inside
from autodrive_p3.data.images import load_image, repo_relative, save_frame
from autodrive_p3.data.keyobjects import (
    clip_box,
    ego_command,
    key_reason,
    object_action,
    p3_class,
    project_box,
)
from autodrive_p3.frames import matrix_yaw, quaternion_matrix, transform_matrix
from autodrive_p3.types import HISTORY, HORIZON, STEP_S, KeyObject, Sample

TABLES = (
    "category",
    "attribute",
    "visibility",
    "instance",
    "sensor",
    "calibrated_sensor",
    "ego_pose",
    "log",
    "scene",
    "sample",
    "sample_data",
    "sample_annotation",
    "map",
)
IMAGE_SIZE = (448, 252)  # paper: nuScenes frames resized to 448x252
N_FRAMES = 6  # paper: 6 CAM_FRONT frames over 3 s
OCC_CATEGORIES = ("vehicle.", "human.")  # what either collision protocol can use
_SCENE_NAME = re.compile(r"^scene-\d{4}$")


def check_tables(dataroot: str | Path, version: str, parse: bool = True) -> None:
    """Each of the 13 tables exists (and, with ``parse``, is a JSON list of records with a token).

    The devkit's own errors name no file; parsing is only done after the devkit failed (see :func:`open_nuscenes`),
    since the real tables are gigabytes.
    """
    folder = Path(dataroot) / version
    if not folder.is_dir():
        raise DatasetError(f"{folder}: nuScenes version folder not found")
    for name in TABLES:
        path = folder / f"{name}.json"
        if not path.is_file():
            raise DatasetError(f"{path}: table file not found")
        if not parse:
            continue
        try:
            records = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise DatasetError(f"{path}: not valid JSON ({e})") from None
        if not isinstance(records, list):
            raise DatasetError(f"{path}: expected a JSON list of records, got {type(records).__name__}")
        for i, r in enumerate(records):
            if not isinstance(r, dict) or "token" not in r:
                raise DatasetError(f"{path}: record {i} has no 'token'")


def open_nuscenes(dataroot: str | Path, version: str):
    """A devkit ``NuScenes``; a load failure is re-raised naming the bad table (or the version folder)."""
    from nuscenes.nuscenes import NuScenes

    check_tables(dataroot, version, parse=False)
    try:
        return NuScenes(version=version, dataroot=str(dataroot), verbose=False)
    except Exception as e:  # the devkit raises JSONDecodeError, KeyError, AssertionError or a bare Exception
        check_tables(dataroot, version)  # names the malformed table, if that is the cause
        raise DatasetError(f"{Path(dataroot) / version}: the devkit cannot load it ({type(e).__name__}: {e})") from e


def scenes_of_split(nusc, split: str) -> list[dict]:
    """Scene records of a devkit split (or all scenes), in table order."""
    if split == "all":
        return list(nusc.scene)
    from nuscenes.utils.splits import create_splits_scenes

    splits = create_splits_scenes()
    if split not in splits:
        raise ValueError(f"split: {split!r} is not a devkit split ({', '.join(sorted(splits))}) or 'all'")
    names = set(splits[split])
    return [s for s in nusc.scene if s["name"] in names]


def default_label(split: str) -> str:
    """P3 split column for a devkit split: the paper trains on nuScenes train and tests on val.

    >>> [default_label(s) for s in ("train", "mini_train", "val", "mini_val", "test", "all")]
    ['train', 'train', 'test', 'test', 'test', 'train']
    """
    return "test" if split in ("val", "mini_val", "test") else "train"


def _get(nusc, table: str, token: str, where: str) -> dict:
    try:
        return nusc.get(table, token)
    except KeyError:
        raise DatasetError(f"{nusc.table_root}/{table}.json: no record {token!r} (referenced by {where})") from None


def _where(nusc, table: str, record: dict) -> str:
    """``<table_root>/<table>.json: record <token>``: where a field error points."""
    return f"{nusc.table_root}/{table}.json: record {record.get('token', '?')!r}"


def _pose_of(nusc, table: str, record: dict) -> np.ndarray:
    """The 4x4 transform of an ``ego_pose`` / ``calibrated_sensor`` record, its fields checked (finite)."""
    where = _where(nusc, table, record)
    return transform_matrix(
        finite_vector(record, "translation", 3, where), finite_vector(record, "rotation", 4, where)
    )


def _sensor_to_global(nusc, sd: dict) -> np.ndarray:
    where = _where(nusc, "sample_data", sd)
    ep = _get(nusc, "ego_pose", field_of(sd, "ego_pose_token", where), f"sample_data {sd['token']}")
    cs = _get(nusc, "calibrated_sensor", field_of(sd, "calibrated_sensor_token", where), f"sample_data {sd['token']}")
    return _pose_of(nusc, "ego_pose", ep) @ _pose_of(nusc, "calibrated_sensor", cs)


def _channel(nusc, sample: dict, channel: str) -> dict:
    token = sample["data"].get(channel)
    if token is None:
        raise DatasetError(f"{nusc.table_root}/sample_data.json: sample {sample['token']} has no {channel} key frame")
    return nusc.get("sample_data", token)


class _CanSpeed:
    """Nearest CAN ``pose`` message's vel[0], per scene; None where the documented fallback applies."""

    def __init__(self, dataroot: Path):
        self.can = None
        if (dataroot / "can_bus").is_dir():
            from nuscenes.can_bus.can_bus_api import NuScenesCanBus

            self.can = NuScenesCanBus(dataroot=str(dataroot))
        self.cache: dict[str, tuple[np.ndarray, np.ndarray] | None] = {}

    def _load(self, scene: str):
        if self.can is None or not _SCENE_NAME.match(scene) or int(scene[-4:]) in self.can.can_blacklist:
            return None
        path = Path(self.can.can_dir) / f"{scene}_pose.json"
        if not path.is_file():
            return None
        try:
            msgs = self.can.get_messages(scene, "pose", print_warnings=False)
            t = np.array([m["utime"] for m in msgs], dtype=float)
            v = np.array([m["vel"][0] for m in msgs], dtype=float)
        except json.JSONDecodeError as e:
            raise DatasetError(f"{path}: not valid JSON ({e})") from None
        except (KeyError, TypeError, IndexError, AssertionError) as e:
            raise DatasetError(f"{path}: CAN pose messages need 'utime' and 'vel' ({e!r})") from None
        return (t, v) if len(t) else None

    def __call__(self, scene: str, timestamp: int) -> float | None:
        if scene not in self.cache:
            self.cache[scene] = self._load(scene)
        entry = self.cache[scene]
        if entry is None:
            return None
        t, v = entry
        return float(v[int(np.argmin(np.abs(t - timestamp)))])


@dataclass(frozen=True)
class _Ann:
    token: str
    instance: str
    category: str
    visibility: int
    center: np.ndarray  # global, (3,)
    rot: np.ndarray  # global 3x3
    wlh: tuple[float, float, float]


def _annotations(nusc, sample: dict) -> list[_Ann]:
    out = []
    for token in sample["anns"]:
        a = _get(nusc, "sample_annotation", token, f"sample {sample['token']}")
        where = _where(nusc, "sample_annotation", a)
        vis = str(a.get("visibility_token", ""))
        out.append(
            _Ann(
                token=token,
                instance=field_of(a, "instance_token", where),
                category=field_of(a, "category_name", where),
                visibility=int(vis) if vis.isdigit() else 4,
                # a NaN centre used to drop the key object silently (every comparison with it is False)
                center=np.asarray(finite_vector(a, "translation", 3, where)),
                rot=quaternion_matrix(finite_vector(a, "rotation", 4, where)),
                wlh=tuple(finite_vector(a, "size", 3, where)),
            )
        )
    return out


def _in_frame(m_inv: np.ndarray, ann: _Ann) -> tuple[float, float, float, float]:
    """(x, y, z, yaw) of an annotation in the frame whose global->frame transform is ``m_inv``."""
    c = m_inv[:3, :3] @ ann.center + m_inv[:3, 3]
    r = m_inv[:3, :3] @ ann.rot
    return float(c[0]), float(c[1]), float(c[2]), matrix_yaw(r)


def build_nuscenes(
    dataroot: str | Path,
    version: str,
    split: str,
    frames_dir: str | Path,
    rules: Rules,
    label: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    workers: int = 1,
) -> Build:
    """Samples and collision GT of every eligible key frame of ``split``; frames are written under ``frames_dir``.

    ``progress(n, total)`` is called after each scene with its number of key frames and the split's total.
    ``workers`` > 1 builds scenes in forked processes (the loaded tables are shared copy-on-write); the result is
    the same, in the same order.
    """
    dataroot = Path(dataroot)
    nusc = open_nuscenes(dataroot, version)
    scenes = scenes_of_split(nusc, split)
    if not scenes:
        raise DatasetError(f"{nusc.table_root}/scene.json: no scene of split {split!r}")
    _JOB.update(nusc=nusc, dataroot=dataroot, scenes=scenes, rules=rules, label=label or default_label(split),
                can_speed=_CanSpeed(dataroot), frames_dir=frames_dir)  # fmt: skip
    total = sum(int(s.get("nbr_samples", 0)) for s in scenes)
    build = Build()
    try:
        if workers > 1:
            with multiprocessing.get_context("fork").Pool(workers) as pool:
                parts = pool.imap(_scene_job, range(len(scenes)))
                for part in parts:
                    _absorb(build, part, progress, total)
        else:
            for k in range(len(scenes)):
                _absorb(build, _scene_job(k), progress, total)
    finally:
        _JOB.clear()
    build.count("nuscenes_scenes", len(scenes))
    return build


_JOB: dict[str, Any] = {}  # what a scene job needs; set before forking so workers inherit it


def _absorb(build: Build, part: Build, progress, total: int) -> None:
    build.samples += part.samples
    build.occupancy += part.occupancy
    for k, v in part.stats.items():
        build.count(k, v)
    if progress:
        progress(int(part.stats.get("nuscenes_key_frames", 0)), total)


def _scene_job(k: int) -> Build:
    """All samples of scene ``k`` of ``_JOB['scenes']`` (a scene's frames belong to it alone)."""
    j = _JOB
    nusc, scene = j["nusc"], j["scenes"][k]
    n_past, n_fut = HISTORY["nuscenes"], HORIZON["nuscenes"]
    build, written = Build(), set()
    samples, token = [], scene["first_sample_token"]
    while token:
        samples.append(_get(nusc, "sample", token, f"scene {scene['name']}"))
        token = samples[-1]["next"]
    lidar = [_channel(nusc, s, "LIDAR_TOP") for s in samples]
    s2g = [_sensor_to_global(nusc, sd) for sd in lidar]
    anns = [_annotations(nusc, s) for s in samples]
    ctx = _SceneTables(nusc, j["dataroot"], scene, samples, lidar, s2g, anns, j["rules"], j["label"], j["can_speed"],
                       j["frames_dir"], written, build)  # fmt: skip
    for i in range(n_past, len(samples) - n_fut):
        _key_frame_sample(ctx, i)
    build.count("nuscenes_key_frames", len(samples))
    build.count("nuscenes_frames_written", len(written))
    return build


@dataclass
class _SceneTables:
    """What every key-frame sample of one scene reads (built once per scene by :func:`_scene_job`)."""

    nusc: Any  # the devkit's NuScenes
    dataroot: Path
    scene: dict
    samples: list[dict]  # the scene's key frames, in order
    lidar: list[dict]  # their LIDAR_TOP sample_data
    s2g: list[np.ndarray]  # LIDAR_TOP sensor -> global, 4x4 per key frame
    anns: list[list[dict]]  # annotations per key frame
    rules: Rules
    label: str  # the P3 split the samples get
    can_speed: Any  # _CanSpeed of the dataroot
    frames_dir: Path
    written: set[str]  # frame tokens already written (consecutive samples share frames)
    build: Build  # where the samples, occupancy and counters go


def _key_frame_sample(ctx: _SceneTables, i: int) -> None:
    """The P3 sample (and collision GT) of key frame ``i`` of ``ctx``'s scene, added to ``ctx.build``."""
    nusc, dataroot, scene, samples, lidar, s2g, anns = (
        ctx.nusc, ctx.dataroot, ctx.scene, ctx.samples, ctx.lidar, ctx.s2g, ctx.anns
    )  # fmt: skip
    rules, label, can_speed, frames_dir, written, build = (
        ctx.rules, ctx.label, ctx.can_speed, ctx.frames_dir, ctx.written, ctx.build
    )  # fmt: skip
    n_past, n_fut = HISTORY["nuscenes"], HORIZON["nuscenes"]
    sample = samples[i]
    inv0 = np.linalg.inv(s2g[i])
    rel = {j: inv0 @ s2g[j] for j in range(i - n_past, i + n_fut + 1)}
    future = [(float(rel[i + k][0, 3]), float(rel[i + k][1, 3])) for k in range(1, n_fut + 1)]
    history = [(float(rel[i - k][0, 3]), float(rel[i - k][1, 3])) for k in range(n_past, 0, -1)]

    speed = can_speed(scene["name"], sample["timestamp"])
    if speed is None:
        build.count("nuscenes_speed_fallback")
        p_prev, p_next = s2g[i - 1][:3, 3], s2g[i + 1][:3, 3]
        dt = (lidar[i + 1]["timestamp"] - lidar[i - 1]["timestamp"]) * 1e-6
        speed = float(np.hypot(*(p_next - p_prev)[:2]) / dt) if dt > 0 else 0.0

    # Frames: CAM_FRONT of key frames i-5..i, each resized once.
    frames, cam_sd = [], None
    for j in range(i - N_FRAMES + 1, i + 1):
        cam_sd = _channel(nusc, samples[j], "CAM_FRONT")
        where = _where(nusc, "sample_data", cam_sd)
        out = Path(frames_dir) / f"{file_token(cam_sd['token'], where)}.jpg"
        if cam_sd["token"] not in written:
            img = load_image(
                inside(dataroot, field_of(cam_sd, "filename", where), f"{where}.filename"), draft=IMAGE_SIZE
            )
            save_frame(img.resize(IMAGE_SIZE, resample=Image.Resampling.BILINEAR), out, rules.jpeg_quality)
            written.add(cam_sd["token"])
        frames.append(repo_relative(out))

    key_objects = _key_objects(nusc, cam_sd, samples, anns, rel, inv0, i, future, rules, build)
    build.samples.append(
        Sample(
            sample_id=sample["token"],
            source="nuscenes",
            split=label,
            scene=scene["name"],
            frames=tuple(frames),
            image_size=IMAGE_SIZE,
            speed=speed,
            history=history,
            command=ego_command(future, rules.command),
            future=future,
            key_objects=tuple(key_objects),
            metric_ref=sample["token"],
        )
    )
    build.occupancy.append(_occupancy_row(sample["token"], anns, inv0, i, n_fut))


def _key_objects(nusc, cam_sd, samples, anns, rel, inv0, i, ego_future, rules, build) -> list[KeyObject]:
    kr, n_fut = rules.keyobjects, HORIZON["nuscenes"]
    cam2g = _sensor_to_global(nusc, cam_sd)
    g2cam = np.linalg.inv(cam2g)
    cs = nusc.get("calibrated_sensor", cam_sd["calibrated_sensor_token"])
    k = np.asarray(cs["camera_intrinsic"], dtype=float)
    if k.shape != (3, 3):
        raise DatasetError(f"{nusc.table_root}/calibrated_sensor.json: {cs['token']}: camera_intrinsic is not 3x3")
    sx, sy = IMAGE_SIZE[0] / cam_sd["width"], IMAGE_SIZE[1] / cam_sd["height"]
    by_instance = [{a.instance: a for a in anns[i + s]} for s in range(1, n_fut + 1)]
    found = []
    for a in anns[i]:
        label = p3_class(a.category)
        if label is None or a.visibility < kr.min_visibility:
            continue
        x, y, _, _ = _in_frame(inv0, a)
        dist = float(np.hypot(x, y))
        if dist > kr.max_distance_m:
            continue
        build.count("nuscenes_candidates")
        w, length, h = a.wlh  # the devkit's size order
        corners = box_corners_3d(a.center, (length, w, h), a.rot)
        cam = g2cam[:3, :3] @ corners + g2cam[:3, 3:4]
        box = project_box(cam, k)
        if box is None:
            continue
        box = clip_box((box[0] * sx, box[1] * sy, box[2] * sx, box[3] * sy), *IMAGE_SIZE)
        if box is None or min(box[2] - box[0], box[3] - box[1]) < kr.min_box_px:
            continue
        fut_global, fut_answer = [], []
        for step in by_instance:
            b = step.get(a.instance)
            if b is None:
                break  # the object left the annotations: its future stops here
            fut_global.append((b.center[0], b.center[1], matrix_yaw(b.rot)))
            bx, by, _, _ = _in_frame(inv0, b)
            fut_answer.append((bx, by))
        reason = key_reason(label, (x, y), fut_answer, ego_future, kr)
        if reason is None:
            continue
        speed = float("nan")
        if not fut_global:
            speed = float(np.hypot(*nusc.box_velocity(a.token)[:2]))
        action = object_action(
            (a.center[0], a.center[1], matrix_yaw(a.rot)), fut_global, rules.action, 3.0, STEP_S, speed
        )
        build.count(f"nuscenes_key_{reason}")
        found.append(KeyObject(label=label, bbox_2d=box, action=action, distance=dist))
    found.sort(key=lambda o: o.distance)
    return found[: kr.max_objects]


def _occupancy_row(token: str, anns: list[list[_Ann]], inv0: np.ndarray, i: int, n_fut: int) -> dict[str, Any]:
    """One ``occupancy.parquet`` row: future vehicle/human boxes in the current LIDAR_TOP frame."""
    seen = {a.instance for j in (i - 2, i - 1, i) if j >= 0 for a in anns[j] if a.visibility != 1}
    boxes = []
    for step in range(1, n_fut + 1):
        for a in anns[i + step] if i + step < len(anns) else []:
            if not a.category.startswith(OCC_CATEGORIES):
                continue
            x, y, _, yaw = _in_frame(inv0, a)
            w, length, _ = a.wlh
            boxes.append(
                {
                    "step": step,
                    "x": x,
                    "y": y,
                    "yaw": yaw,
                    "length": length,
                    "width": w,
                    "category": a.category,
                    "seen": a.instance in seen,
                }
            )
    return {"metric_ref": token, "valid": [i + s < len(anns) for s in range(1, n_fut + 1)], "boxes": boxes}
