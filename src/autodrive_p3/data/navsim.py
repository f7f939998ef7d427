"""NAVSIM (OpenScene ``navsim_logs`` + ``sensor_blobs``, real or synthetic) -> P3 samples.

Layout read: ``<root>/navsim_logs/<split>/<log>.pkl`` (a list of frame dicts at 2 Hz, keys as in
``docs/metrics.md`` §2.8), ``<root>/sensor_blobs/<split>/<cams[..]['data_path']>``, and optionally
``<root>/metric_cases/<split>.jsonl`` (``p3-metric-case/1``, one per scene token).

Log pickles are read with :class:`RestrictedUnpickler`: only plain builtins and numpy arrays/scalars/dtypes can be
constructed; any other global (``os.system``, ``builtins.eval``, a class) is refused with :class:`UnsafePickleError`
naming the file and the global, before anything runs.

One sample per frame ``i`` with 3 frames before it and 8 after it in the log (every ``frame_interval``-th such
frame), as navsim's ``SceneFilter(num_history_frames=4)``: the scene token is the current frame's token and is the
sample's ``metric_ref``. When a metric-case file exists, frames without a case are skipped (and counted).

* **frames**: for the 4 frames i-3..i (2 Hz), CAM_L0, CAM_F0 and CAM_R0 cropped as the authors do on 1920x1080
  (L0/R0 ``[28:-28, 416:-416]``, F0 ``[:-56]``), concatenated left to right and resized to 672x168. Other image sizes
  get the same crops scaled proportionally (``round(28 * H / 1080)`` rows, ``round(416 * W / 1920)`` columns; F0 loses
  twice the L0/R0 row crop at the bottom so the three crops keep one height). Written once per frame token.
* **ego**: ``ego_status`` = ``ego_dynamic_state`` [vx, vy, ax, ay]; ``speed`` = hypot(vx, vy); ``history`` = the 4
  poses i-3..i (the last is the origin) and ``future`` = the 8 poses i+1..i+8 relative to the current rear axle,
  converted to the answer frame by :func:`autodrive_p3.frames.navsim_to_answer`; ``future_heading`` = their headings.
* **command**: the one-hot ``driving_command`` (left, forward, right, unknown) -> left / straight / right / straight,
  except ``stop`` when the ego moves less than ``command.stop_distance_m`` in 3 s (the paper's NAVSIM commands
  include stop, which the one-hot does not have).
* **key objects**: ``anns`` boxes (ego frame) with :mod:`autodrive_p3.data.keyobjects`; classes from ``gt_names``
  (``vehicle`` is a car, or a truck when longer than ``large_vehicle_length_m``; the six P3 class names pass
  through); the 2D box is the union of its projections into the three crops, in the stitched 672x168 space; the
  action from the same track's boxes in the next 6 frames (3 s).
"""

from __future__ import annotations

import io
import json
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from autodrive_p3.boxes import box_corners_3d
from autodrive_p3.data.common import Build, DatasetError, Rules, file_token, finite_vector, inside
from autodrive_p3.data.images import load_image, repo_relative, save_frame
from autodrive_p3.data.keyobjects import clip_box, key_reason, object_action, project_box
from autodrive_p3.frames import global_to_local, navsim_to_answer, quaternion_yaw, transform_matrix
from autodrive_p3.types import CLASSES, HISTORY, HORIZON, STEP_S, KeyObject, Sample

IMAGE_SIZE = (672, 168)  # paper: the stitched NAVSIM input
CAMERAS = ("CAM_L0", "CAM_F0", "CAM_R0")  # stitched left to right
COMMAND_ONE_HOT = ("left", "straight", "right", "straight")  # navsim (left, forward, right, unknown)
OBJECT_STEPS = 6  # an object's action looks 3 s ahead

_SAFE_GLOBALS = frozenset(
    {
        (m, n)
        for m in ("builtins", "__builtin__")
        for n in ("set", "frozenset", "complex", "bytes", "bytearray", "slice", "range")
    }
    | {(m, n) for m in ("numpy.core.multiarray", "numpy._core.multiarray") for n in ("_reconstruct", "scalar")}
    | {(m, "_frombuffer") for m in ("numpy.core.numeric", "numpy._core.numeric")}  # arrays under protocol 5
    | {("numpy", "ndarray"), ("numpy", "dtype")}
    | {("_codecs", "encode")}  # protocol <= 2 stores bytes (numpy buffers) as latin-1 text; a pure conversion
)


class UnsafePickleError(DatasetError, pickle.UnpicklingError):
    """A pickle asked for a global outside builtins + numpy arrays; nothing from it was executed."""


class RestrictedUnpickler(pickle.Unpickler):
    """Unpickler that constructs only builtin containers/scalars and numpy arrays (see ``_SAFE_GLOBALS``).

    >>> import pickle, numpy as np
    >>> RestrictedUnpickler(io.BytesIO(pickle.dumps([{"a": np.eye(2)}])), "x.pkl").load()[0]["a"].shape
    (2, 2)
    >>> class Evil:
    ...     def __reduce__(self):
    ...         return (print, ("pwned",))
    >>> RestrictedUnpickler(io.BytesIO(pickle.dumps(Evil())), "x.pkl").load()  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    autodrive_p3.data.navsim.UnsafePickleError: x.pkl: refused to load global builtins.print ...
    """

    def __init__(self, file, name: str | Path):
        super().__init__(file)
        self.name = str(name)

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _SAFE_GLOBALS:
            return super().find_class(module, name)
        raise UnsafePickleError(
            f"{self.name}: refused to load global {module}.{name} (only builtins and numpy arrays are allowed)"
        )


def load_log(path: str | Path) -> list[dict[str, Any]]:
    """The frame dicts of one log pickle, read safely; errors name the file."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: log file not found")
    try:
        frames = RestrictedUnpickler(io.BytesIO(path.read_bytes()), path).load()
    except UnsafePickleError:
        raise
    except Exception as e:  # truncated or garbage bytes surface as many exception types
        raise DatasetError(f"{path}: not a readable log pickle ({type(e).__name__}: {e})") from None
    if not isinstance(frames, list) or not all(isinstance(f, dict) for f in frames):
        raise DatasetError(f"{path}: expected a list of frame dicts, got {type(frames).__name__}")
    return frames


def _field(frame: dict, key: str, where: str) -> Any:
    if key not in frame:
        raise DatasetError(f"{where}: missing field {key!r}")
    return frame[key]


def _pose(frame: dict, where: str) -> tuple[float, float, float]:
    t = finite_vector(frame, "ego2global_translation", 3, where)
    q = finite_vector(frame, "ego2global_rotation", 4, where)
    return t[0], t[1], quaternion_yaw(q)


def p3_class_navsim(name: str, length: float, large_vehicle_length_m: float) -> str | None:
    """P3 class of a NAVSIM ``gt_names`` entry (OpenScene has one ``vehicle`` class; size tells trucks apart).

    >>> p3_class_navsim("vehicle", 4.5, 6.5), p3_class_navsim("vehicle", 9.0, 6.5), p3_class_navsim("barrier", 1, 6.5)
    ('car', 'truck', None)
    """
    if name == "vehicle":
        return "truck" if length > large_vehicle_length_m else "car"
    return name if name in CLASSES else None


def crop_boxes(width: int, height: int) -> dict[str, tuple[int, int, int, int]]:
    """(left, top, right, bottom) crop per camera for images of ``width`` x ``height`` (see the module docstring).

    >>> crop_boxes(1920, 1080)["CAM_L0"], crop_boxes(1920, 1080)["CAM_F0"]
    ((416, 28, 1504, 1052), (0, 0, 1920, 1024))
    """
    rows, cols = round(28 * height / 1080), round(416 * width / 1920)
    side = (cols, rows, width - cols, height - rows)
    return {"CAM_L0": side, "CAM_F0": (0, 0, width, height - 2 * rows), "CAM_R0": side}


class _Stitcher:
    """Crops, stitches and resizes the three cameras; maps camera pixels to stitched pixels."""

    def __init__(self, sizes: dict[str, tuple[int, int]]):
        self.crops = {c: crop_boxes(*sizes[c])[c] for c in CAMERAS}
        heights = {c: b[3] - b[1] for c, b in self.crops.items()}
        if len(set(heights.values())) != 1:
            raise DatasetError(f"cameras {CAMERAS} give crops of different heights {heights}; sizes {sizes}")
        self.offsets, x = {}, 0
        for c in CAMERAS:
            self.offsets[c] = x
            x += self.crops[c][2] - self.crops[c][0]
        self.sx, self.sy = IMAGE_SIZE[0] / x, IMAGE_SIZE[1] / heights[CAMERAS[0]]
        self.width = x

    def image(self, images: dict[str, Image.Image]) -> Image.Image:
        out = Image.new("RGB", (self.width, round(IMAGE_SIZE[1] / self.sy)))
        for c in CAMERAS:
            out.paste(images[c].crop(self.crops[c]), (self.offsets[c], 0))
        return out.resize(IMAGE_SIZE, resample=Image.Resampling.BILINEAR)

    def box(self, cam: str, box: tuple[float, ...]) -> tuple[float, float, float, float] | None:
        left, top, right, bottom = self.crops[cam]
        b = clip_box((box[0] - left, box[1] - top, box[2] - left, box[3] - top), right - left, bottom - top)
        if b is None:
            return None
        o = self.offsets[cam]
        return (b[0] + o) * self.sx, b[1] * self.sy, (b[2] + o) * self.sx, b[3] * self.sy


def stitch(images: dict[str, Image.Image]) -> Image.Image:
    """The 672x168 model-input frame of one frame's CAM_L0, CAM_F0, CAM_R0 images (cropped, stitched, resized as
    :func:`build_navsim` writes them; the closed loop builds its frames with it)."""
    return _Stitcher({c: images[c].size for c in CAMERAS}).image(images)


def default_label(split: str) -> str:
    """P3 split column of a navsim_logs folder: ``test`` (navtest is drawn from it) or ``train`` (trainval, mini).

    >>> [default_label(s) for s in ("trainval", "test", "private_test_e2e", "mini")]
    ['train', 'test', 'test', 'train']
    """
    return "test" if "test" in split else "train"


def metric_case_tokens(path: Path) -> set[str] | None:
    """Tokens of a ``metric_cases/<split>.jsonl`` file, or None if there is none."""
    if not path.is_file():
        return None
    tokens = set()
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                tokens.add(json.loads(line)["token"])
            except (json.JSONDecodeError, KeyError, TypeError) as e:
                raise DatasetError(f"{path}: line {n}: not a metric case with a 'token' ({e!r})") from None
    return tokens


def build_navsim(
    root: str | Path,
    split: str,
    frames_dir: str | Path,
    rules: Rules,
    label: str | None = None,
    frame_interval: int = 1,
    large_vehicle_length_m: float = 6.5,
    progress: Callable[[int, int], None] | None = None,
) -> Build:
    """Samples of every log of ``navsim_logs/<split>``; ``label`` is the P3 split (default from the folder name).

    ``progress(1, n_logs)`` is called after each log.
    """
    root = Path(root)
    log_dir = root / "navsim_logs" / split
    logs = sorted(log_dir.glob("*.pkl"))
    if not logs:
        raise DatasetError(f"{log_dir}: no log pickles (*.pkl) found")
    label = label or default_label(split)
    cases = metric_case_tokens(root / "metric_cases" / f"{split}.jsonl")
    ctx = {
        "blobs": root / "sensor_blobs" / split,
        "frames_dir": Path(frames_dir),
        "rules": rules,
        "label": label,
        "large": large_vehicle_length_m,
        "quality": rules.jpeg_quality,
        "written": set(),  # frame tokens whose stitched jpg exists
        "stitchers": {},  # per camera-size tuple
    }
    build = Build()
    for log in logs:
        frames = load_log(log)
        n_past, n_fut = HISTORY["navsim"], HORIZON["navsim"]
        for i in range(n_past - 1, len(frames) - n_fut, frame_interval):
            token = _field(frames[i], "token", f"{log}: frame {i}")
            if cases is not None and token not in cases:
                build.count("navsim_skipped_no_metric_case")
                continue
            _frame_sample(log, frames, i, ctx, build)
        build.count("navsim_logs")
        build.count("navsim_log_frames", len(frames))
        if progress:
            progress(1, len(logs))
    build.count("navsim_frames_written", len(ctx["written"]))
    return build


def _frame_sample(log: Path, frames: list[dict], i: int, ctx: dict, build: Build) -> None:
    """The P3 sample of frame ``i`` of ``log`` (its stitched frames written once), added to ``build``."""
    n_past, n_fut = HISTORY["navsim"], HORIZON["navsim"]
    where = f"{log}: frame {i}"
    cur = frames[i]
    origin = _pose(cur, where)
    poses = np.array([_pose(frames[j], f"{log}: frame {j}") for j in range(i - n_past + 1, i + n_fut + 1)])
    local = navsim_to_answer(global_to_local(poses, origin))
    history, future = local[:n_past, :2], local[n_past:, :2]
    ego = np.asarray(_field(cur, "ego_dynamic_state", where), dtype=float).reshape(-1)
    if ego.size < 4:
        raise DatasetError(f"{where}: ego_dynamic_state needs [vx, vy, ax, ay], got {ego.tolist()}")
    one_hot = np.asarray(_field(cur, "driving_command", where)).reshape(-1)
    if one_hot.size != 4:
        raise DatasetError(f"{where}: driving_command must be a one-hot of 4, got {one_hot.tolist()}")
    command = COMMAND_ONE_HOT[int(np.argmax(one_hot))]
    if np.hypot(*future[5]) < ctx["rules"].command.stop_distance_m:  # 3 s displacement, as for nuScenes
        command = "stop"

    paths = []
    for j in range(i - n_past + 1, i + 1):
        fj, wj = frames[j], f"{log}: frame {j}"
        out = ctx["frames_dir"] / f"{file_token(_field(fj, 'token', wj), wj)}.jpg"
        if fj["token"] not in ctx["written"]:
            images = {c: load_image(path) for c, path in _camera_paths(fj, wj, ctx["blobs"]).items()}
            save_frame(_stitcher(ctx, {c: im.size for c, im in images.items()}).image(images), out, ctx["quality"])
            ctx["written"].add(fj["token"])
        paths.append(repo_relative(out))
    # The current frame was just decoded above; its header gives the sizes the box projection needs.
    sizes = {}
    for c, path in _camera_paths(cur, where, ctx["blobs"]).items():
        with Image.open(path) as im:
            sizes[c] = im.size
    stitch = _stitcher(ctx, sizes)
    key_objects = _key_objects(log, frames, i, future, stitch, ctx, build)
    build.samples.append(
        Sample(
            sample_id=cur["token"],
            source="navsim",
            split=ctx["label"],
            scene=str(cur.get("log_name", log.stem)),
            frames=tuple(paths),
            image_size=IMAGE_SIZE,
            speed=float(np.hypot(ego[0], ego[1])),
            history=[tuple(p) for p in history],
            command=command,
            future=[tuple(p) for p in future],
            key_objects=tuple(key_objects),
            ego_status=tuple(float(v) for v in ego[:4]),
            future_heading=tuple(float(h) for h in local[n_past:, 2]),
            metric_ref=cur["token"],
        )
    )


def _camera_paths(frame: dict, where: str, blobs: Path) -> dict[str, Path]:
    """Each camera's blob path, checked to stay under ``blobs`` (an absolute or ``../`` data_path is refused)."""
    cams = _field(frame, "cams", where)
    if not isinstance(cams, dict):
        raise DatasetError(f"{where}: cams is not a dict of channels")
    return {
        c: inside(
            blobs,
            _field(_field(cams, c, f"{where}: cams"), "data_path", f"{where}: cams.{c}"),
            f"{where}: cams.{c}.data_path",
        )
        for c in CAMERAS
    }


def _stitcher(ctx: dict, sizes: dict[str, tuple[int, int]]) -> _Stitcher:
    key = tuple(sizes[c] for c in CAMERAS)
    if key not in ctx["stitchers"]:
        ctx["stitchers"][key] = _Stitcher(sizes)
    return ctx["stitchers"][key]


def _ego_to_cam(frame: dict, cam: str, where: str) -> tuple[np.ndarray, np.ndarray]:
    """(4x4 ego->camera transform, 3x3 intrinsic) of one camera of a frame."""
    c = frame["cams"][cam]
    l2e = transform_matrix(_field(frame, "lidar2ego_translation", where), _field(frame, "lidar2ego_rotation", where))
    s2l = np.eye(4)
    s2l[:3, :3] = np.asarray(_field(c, "sensor2lidar_rotation", f"{where}: cams.{cam}"), dtype=float)
    s2l[:3, 3] = np.asarray(_field(c, "sensor2lidar_translation", f"{where}: cams.{cam}"), dtype=float)
    return np.linalg.inv(l2e @ s2l), np.asarray(_field(c, "cam_intrinsic", f"{where}: cams.{cam}"), dtype=float)


def _boxes(frame: dict, where: str) -> tuple[np.ndarray, list[str], list[str], np.ndarray]:
    anns = _field(frame, "anns", where)
    boxes = np.asarray(_field(anns, "gt_boxes", f"{where}: anns"), dtype=float).reshape(-1, 7)
    names = [str(n) for n in _field(anns, "gt_names", f"{where}: anns")]
    tracks = [str(t) for t in _field(anns, "track_tokens", f"{where}: anns")]
    vel = np.asarray(anns.get("gt_velocity_3d", np.zeros((len(boxes), 3))), dtype=float).reshape(-1, 3)
    if not len(boxes) == len(names) == len(tracks):
        raise DatasetError(f"{where}: anns gt_boxes, gt_names and track_tokens differ in length")
    return boxes, names, tracks, vel


def _key_objects(log, frames, i, ego_future, stitch, ctx, build) -> list[KeyObject]:
    rules, kr = ctx["rules"], ctx["rules"].keyobjects
    where = f"{log}: frame {i}"
    if "anns" not in frames[i]:  # the private test split ships without annotations
        build.count("navsim_frames_without_anns")
        return []
    boxes, names, tracks, vel = _boxes(frames[i], where)
    origin = _pose(frames[i], where)
    cams = {c: _ego_to_cam(frames[i], c, where) for c in CAMERAS}
    futures: dict[str, list[np.ndarray]] = {t: [] for t in tracks}
    alive = set(tracks)
    for j in range(i + 1, min(i + 1 + OBJECT_STEPS, len(frames))):
        if "anns" not in frames[j]:
            break
        fb, _, ft, _ = _boxes(frames[j], f"{log}: frame {j}")
        pose_j = _pose(frames[j], f"{log}: frame {j}")
        idx = {t: k for k, t in enumerate(ft)}
        for t in list(alive):
            if t not in idx:
                alive.discard(t)  # the track ended: its future stops here
                continue
            b = fb[idx[t]]
            c, s = np.cos(pose_j[2]), np.sin(pose_j[2])  # ego_j -> global
            futures[t].append(
                np.array([pose_j[0] + c * b[0] - s * b[1], pose_j[1] + s * b[0] + c * b[1], pose_j[2] + b[6]])
            )
    found = []
    for b, name, track, v in zip(boxes, names, tracks, vel, strict=True):
        label = p3_class_navsim(name, b[3], ctx["large"])
        dist = float(np.hypot(b[0], b[1]))
        if label is None or dist > kr.max_distance_m:
            continue
        build.count("navsim_candidates")
        corners = box_corners_3d(b[:3], b[3:6], b[6])
        union = None
        for c, (e2c, k) in cams.items():
            raw = project_box(e2c[:3, :3] @ corners + e2c[:3, 3:4], k)
            part = stitch.box(c, raw) if raw is not None else None
            if part is not None:
                union = part if union is None else (*np.minimum(union[:2], part[:2]), *np.maximum(union[2:], part[2:]))
        if union is None or min(union[2] - union[0], union[3] - union[1]) < kr.min_box_px:
            continue
        fut_global = futures[track]
        fut_answer = navsim_to_answer(global_to_local(np.array(fut_global).reshape(-1, 3), origin))[:, :2]
        pos = navsim_to_answer(np.array([b[0], b[1]]))
        reason = key_reason(label, pos, fut_answer, ego_future, kr)
        if reason is None:
            continue
        c, s = np.cos(origin[2]), np.sin(origin[2])
        pose0 = (origin[0] + c * b[0] - s * b[1], origin[1] + s * b[0] + c * b[1], origin[2] + b[6])
        action = object_action(pose0, fut_global, rules.action, 3.0, STEP_S, float(np.hypot(v[0], v[1])))
        build.count(f"navsim_key_{reason}")
        found.append(KeyObject(label=label, bbox_2d=tuple(float(x) for x in union), action=action, distance=dist))
    found.sort(key=lambda o: o.distance)
    return found[: kr.max_objects]
