"""Pictures of written world frames with their annotations projected, read back through the public formats.

* :func:`show_nuscenes`: a CAM_FRONT key frame as the official devkit serves it (``get_sample_data`` boxes in the
  camera frame, projected with the calibrated intrinsics), 3D box edges and labels drawn on top.
* :func:`show_navsim`: the CAM_L0 | CAM_F0 | CAM_R0 images of one log frame side by side, with the ``anns``
  boxes (ego frame) projected through each camera's sensor2lidar and the log's lidar2ego.

Both only read what the writers wrote, so a wrong calibration shows up as boxes off their objects.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

COLOURS = {
    "car": (255, 158, 0), "bus": (255, 69, 0), "truck": (255, 99, 71), "bicycle": (220, 20, 60),
    "motorcycle": (255, 61, 99), "pedestrian": (0, 0, 230), "vehicle": (255, 158, 0),
}  # fmt: skip
EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]
SHORT = {"vehicle.car": "car", "vehicle.bus.rigid": "bus", "vehicle.truck": "truck", "vehicle.bicycle": "bicycle",
         "vehicle.motorcycle": "motorcycle", "human.pedestrian.adult": "pedestrian"}  # fmt: skip


def _draw_box(draw: ImageDraw.ImageDraw, uv: np.ndarray, label: str, scale: float) -> None:
    colour = COLOURS.get(label, (255, 255, 0))
    pts = [(float(u) * scale, float(v) * scale) for u, v in uv]
    for a, b in EDGES:
        draw.line([pts[a], pts[b]], fill=colour, width=max(1, int(scale)))
    x, y = min(p[0] for p in pts), min(p[1] for p in pts)
    draw.text((x + 1, y - 11), label, fill=colour)


def _project(corners_cam: np.ndarray, k: np.ndarray) -> np.ndarray | None:
    """float[8, 3] camera-frame corners -> float[8, 2] pixels, or None if any corner is behind the camera."""
    if np.any(corners_cam[:, 2] <= 0.1):
        return None
    p = corners_cam @ k.T
    return p[:, :2] / p[:, 2:3]


def show_nuscenes(root: Path, version: str, scene: str | None, index: int, out: Path, scale: int = 2) -> Path:
    """Draw key frame ``index`` of ``scene`` (default: the first scene) with its annotation boxes; returns ``out``."""
    from nuscenes.nuscenes import NuScenes
    from nuscenes.utils.geometry_utils import BoxVisibility

    nusc = NuScenes(version, str(root), verbose=False)
    rec = next((s for s in nusc.scene if scene is None or s["name"] == scene), None)
    if rec is None:
        raise ValueError(f"{root}/{version}/scene.json: no scene named {scene!r}")
    token = rec["first_sample_token"]
    for _ in range(index):
        token = nusc.get("sample", token)["next"] or token
    sample = nusc.get("sample", token)
    path, boxes, k = nusc.get_sample_data(sample["data"]["CAM_FRONT"], box_vis_level=BoxVisibility.ANY)
    img = Image.open(path).convert("RGB")
    img = img.resize((img.width * scale, img.height * scale), Image.BICUBIC)
    draw = ImageDraw.Draw(img)
    for box in sorted(boxes, key=lambda b: -float(np.linalg.norm(b.center))):
        uv = _project(box.corners().T, k)
        if uv is not None:
            _draw_box(draw, uv, SHORT.get(box.name, box.name), scale)
    draw.text((6, 4), f"{rec['name']}  sample {index}  CAM_FRONT  ({len(boxes)} boxes)", fill=(255, 255, 255))
    _save(img, out)
    return out


def _save(img: Image.Image, out: Path) -> None:
    """PNG with a 256-colour palette: a fraction of the size, the same picture to the eye."""
    out.parent.mkdir(parents=True, exist_ok=True)
    img.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(out, optimize=True)


def show_navsim(root: Path, split: str, log: str, frame: int, out: Path, scale: int = 1) -> Path:
    """Draw frame ``frame`` of NAVSIM log ``log`` (three cameras side by side) with its boxes; returns ``out``."""
    from autodrive_p3.world.camera import box_corners

    path = root / "navsim_logs" / split / f"{log}.pkl"
    frames = _safe_load(path)
    f = frames[frame]
    r_l, t_l = f["lidar2ego"][:3, :3], f["lidar2ego"][:3, 3]
    tiles = []
    for ch in ("CAM_L0", "CAM_F0", "CAM_R0"):
        cam = f["cams"][ch]
        img = Image.open(root / "sensor_blobs" / split / cam["data_path"]).convert("RGB")
        img = img.resize((img.width * scale, img.height * scale), Image.BICUBIC)
        draw = ImageDraw.Draw(img)
        # camera -> ego: R = R_l @ sensor2lidar_rotation, t = R_l @ sensor2lidar_translation + t_l
        r = r_l @ cam["sensor2lidar_rotation"]
        t = r_l @ cam["sensor2lidar_translation"] + t_l
        boxes = f["anns"]["gt_boxes"]
        order = np.argsort(-np.hypot(boxes[:, 0], boxes[:, 1]))
        for j in order:
            x, y, z, length, width, height, yaw = boxes[j]
            corners = box_corners(x, y, z, yaw, length, width, height)
            corners = corners[[4, 5, 6, 7, 0, 1, 2, 3]]  # top first, like the devkit's corner order
            uv = _project((corners - t) @ r, cam["cam_intrinsic"])
            if uv is not None and (uv[:, 0].max() > 0 and uv[:, 0].min() < img.width / scale):
                _draw_box(draw, uv, f["anns"].get("gt_classes", f["anns"]["gt_names"])[j], scale)
        draw.text((6, 4), ch, fill=(255, 255, 255))
        tiles.append(img)
    canvas = Image.new("RGB", (sum(t.width for t in tiles), tiles[0].height))
    x = 0
    for tile in tiles:
        canvas.paste(tile, (x, 0))
        x += tile.width
    _save(canvas, out)
    return out


SAFE_GLOBALS = {
    *(("builtins", n) for n in ("list", "dict", "tuple", "set", "frozenset", "bytearray", "bytes", "str", "int",
                                "float", "bool", "complex")),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy", "ndarray"), ("numpy", "dtype"),
}  # fmt: skip


class _Restricted(pickle.Unpickler):
    """Plain containers and numpy arrays only: what the world writes, and nothing that could run code."""

    def find_class(self, module: str, name: str):
        if (module, name) in SAFE_GLOBALS:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name}")


def _safe_load(path: Path):
    try:
        return _Restricted(io.BytesIO(path.read_bytes())).load()
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such NAVSIM log") from None
    except pickle.UnpicklingError as e:
        raise ValueError(f"{path}: {e}") from None
