"""``autodrive-p3 show SAMPLE_ID``: one PNG with a sample's frames, key-object boxes and labels, the GT trajectory
projected on the last (front) frame, and a bird's-eye view of history and future in the answer frame.

With ``--predictions F`` a model's answer is drawn beside the ground truth (:class:`Overlay`): its perceived boxes
with their labels and predicted actions (cyan, dashed), its plan on the front image and in the BEV (blue), and
whether the answer parsed (else the failure reason; an unparsable answer is planned by constant velocity, as the
evaluate stage scored it).

The trajectory projection needs the camera calibration, which samples do not store: it is read from the dataset
root the sample was built from (nuScenes: CAM_FRONT and LIDAR_TOP of the sample token through the devkit; NAVSIM:
CAM_F0 of the frame with that token in the logs). Waypoints are drawn on the ground plane; without a root the
image panel shows the boxes only.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autodrive_p3.answer import TAGS, parse
from autodrive_p3.data.store import read_samples
from autodrive_p3.frames import answer_to_navsim
from autodrive_p3.types import HORIZON, Sample


@dataclass(frozen=True)
class Overlay:
    """A model's answer to one sample: boxes (pixels of the model-input frame) with their label and predicted
    action, the plan it was scored on (float[T, 2], answer frame, m) and a one-line note (parsed / why not)."""

    boxes: tuple[tuple[tuple[float, float, float, float], str], ...]
    plan: np.ndarray | None
    note: str


def sections(text: str | None) -> dict[str, str]:
    """The text of each of the six tags found in ``text`` (display only: lenient, unlike ``answer.parse``).

    >>> sections("<think_planning>go</think_planning>")["think_planning"]
    'go'
    """
    found = {}
    for tag in TAGS:
        m = re.search(f"<{tag}>(.*?)</{tag}>", text or "", re.S)
        if m:
            found[tag] = m.group(1).strip()
    return found


def overlay(record: dict[str, Any], sample: Sample) -> Overlay:
    """The :class:`Overlay` of a predictions record (the evaluate stage's row, or ``sample_id`` + ``text`` /
    ``planning``): the plan is the record's scored ``planning`` when it has one, else the parsed answer's."""
    text = record.get("text") or record.get("completion")
    labels: dict[tuple[float, ...], list[str]] = {}
    plan = record.get("planning") if record.get("planning") is not None else record.get("trajectory")
    note = "trajectory only"
    if text is not None:
        a = parse(text, n_waypoints=HORIZON[sample.source])
        if a.ok:
            for o in a.perception:
                labels.setdefault(o.bbox_2d, []).append(o.label)
            for o in a.prediction:
                labels.setdefault(o.bbox_2d, []).append(f"-> {o.action}")
            plan = plan if plan is not None else [list(p) for p in a.planning]
            note = "parsed"
        else:
            note = f"unparsable ({a.reason}: {a.detail})"
            if record.get("fallback"):
                note += ", planned by constant velocity"
    boxes = tuple((tuple(b), " ".join(t)) for b, t in labels.items())
    points = None if plan is None else np.asarray(plan, dtype=np.float64)[:, :2]
    return Overlay(boxes, points, note)


def find_sample(sample_id: str, files: list[Path]) -> Sample:
    """The sample with this id in the first of ``files`` that has it."""
    for f in files:
        if Path(f).exists():
            for s in read_samples(f):
                if s.sample_id == sample_id:
                    return s
    raise KeyError(f"sample {sample_id!r} not found in {', '.join(str(f) for f in files)}")


def _project(k: np.ndarray, pts_cam: np.ndarray) -> np.ndarray:
    front = pts_cam[2] > 0.5
    uv = k @ pts_cam[:, front]
    return (uv[:2] / uv[2:3]).T


def nuscenes_trajectory_pixels(sample: Sample, dataroot: Path, version: str, points=None) -> np.ndarray:
    """float[N, 2] pixels (448x252 space) of ``points`` (answer frame, default the GT future) on the ground, seen by
    the last CAM_FRONT frame."""
    from autodrive_p3.data.nuscenes import IMAGE_SIZE, _sensor_to_global, open_nuscenes

    nusc = open_nuscenes(dataroot, version)
    rec = nusc.get("sample", sample.metric_ref)
    lidar = nusc.get("sample_data", rec["data"]["LIDAR_TOP"])
    cam = nusc.get("sample_data", rec["data"]["CAM_FRONT"])
    cs_l = nusc.get("calibrated_sensor", lidar["calibrated_sensor_token"])
    cs_c = nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])
    xy = sample.future if points is None else points
    pts = np.array([[x, y, -cs_l["translation"][2], 1.0] for x, y in xy]).T  # ground below the lidar
    pts_cam = (np.linalg.inv(_sensor_to_global(nusc, cam)) @ _sensor_to_global(nusc, lidar) @ pts)[:3]
    uv = _project(np.asarray(cs_c["camera_intrinsic"]), pts_cam)
    return uv * [IMAGE_SIZE[0] / cam["width"], IMAGE_SIZE[1] / cam["height"]]


def navsim_trajectory_pixels(sample: Sample, root: Path, points=None) -> np.ndarray:
    """float[N, 2] pixels (stitched 672x168 space) of ``points`` (answer frame, default the GT future) on the
    ground, seen by CAM_F0."""
    from PIL import Image

    from autodrive_p3.data.navsim import CAMERAS, _ego_to_cam, _Stitcher, load_log

    for log in sorted((root / "navsim_logs").glob("*/*.pkl")):
        for frame in load_log(log):
            if frame.get("token") != sample.metric_ref:
                continue
            blobs = root / "sensor_blobs" / log.parent.name
            sizes = {}
            for c in CAMERAS:
                with Image.open(blobs / frame["cams"][c]["data_path"]) as im:
                    sizes[c] = im.size
            st = _Stitcher(sizes)
            e2c, k = _ego_to_cam(frame, "CAM_F0", str(log))
            ego = answer_to_navsim(np.asarray(sample.future if points is None else points))
            pts = np.vstack([ego.T, np.zeros(len(ego)), np.ones(len(ego))])
            uv = _project(k, (e2c @ pts)[:3])
            left, top = st.crops["CAM_F0"][:2]
            return np.column_stack([(uv[:, 0] - left + st.offsets["CAM_F0"]) * st.sx, (uv[:, 1] - top) * st.sy])
    raise KeyError(f"token {sample.metric_ref!r} not found in {root / 'navsim_logs'}")


def render(
    sample: Sample,
    out: Path,
    trajectory_px: np.ndarray | None = None,
    answer: Overlay | None = None,
    plan_px: np.ndarray | None = None,
) -> Path:
    """Write the PNG and return its path; ``answer`` (its plan at ``plan_px`` on the front image) beside the GT."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    n = len(sample.frames)
    fig = plt.figure(figsize=(max(12, 2.2 * n), 7.5))
    grid = fig.add_gridspec(2, n, height_ratios=[1, 3])
    for i, f in enumerate(sample.frames):
        ax = fig.add_subplot(grid[0, i])
        ax.imshow(Image.open(f))
        ax.set_title(f"t-{(n - 1 - i) * 0.5:.1f}s", fontsize=8)
        ax.axis("off")
    main = fig.add_subplot(grid[1, : max(1, n - 2)])
    main.imshow(Image.open(sample.frames[-1]))
    w, h = sample.image_size
    main.set_xlim(0, w), main.set_ylim(h, 0)
    for o in sample.key_objects:
        x1, y1, x2, y2 = o.bbox_2d
        main.add_patch(plt.Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, color="yellow", lw=1.5))
        main.text(x1, y1 - 2, f"{o.label}: {o.action} ({o.distance:.0f} m)", color="yellow", fontsize=8)
    if answer is not None:
        for (x1, y1, x2, y2), label in answer.boxes:
            main.add_patch(plt.Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, color="cyan", lw=1.5, ls="--"))
            main.text(x1, y2 + 9, label, color="cyan", fontsize=8)
    if trajectory_px is not None and len(trajectory_px):
        main.plot(trajectory_px[:, 0], trajectory_px[:, 1], "o-", color="red", ms=4, lw=1.5, label="GT future")
    if plan_px is not None and len(plan_px):
        main.plot(plan_px[:, 0], plan_px[:, 1], "o-", color="tab:blue", ms=4, lw=1.5, label="model plan")
    if main.get_legend_handles_labels()[0]:
        main.legend(loc="lower right", fontsize=8)
    title = (
        f"{sample.sample_id} ({sample.source}, {sample.split}): command {sample.command}, speed {sample.speed:.1f} m/s"
    )
    if answer is not None:
        title += f"\nmodel (cyan / blue): {answer.note}"
    main.set_title(title, fontsize=9)
    main.axis("off")
    bev = fig.add_subplot(grid[1, max(1, n - 2) :])
    hist, fut = np.asarray(sample.history), np.asarray(sample.future)
    bev.plot(hist[:, 0], hist[:, 1], "o-", color="gray", ms=3, label="history")
    bev.plot(fut[:, 0], fut[:, 1], "o-", color="red", ms=3, label="GT future")
    shown = [hist, fut, [[0.0, -3.0], [0.0, 5.0]]]
    if answer is not None and answer.plan is not None:
        bev.plot(answer.plan[:, 0], answer.plan[:, 1], "o--", color="tab:blue", ms=3, label="model plan")
        shown.append(answer.plan)
    bev.add_patch(plt.Rectangle((-0.925, -1.5), 1.85, 4.084, color="tab:blue", alpha=0.6))
    pts = np.vstack(shown)
    lo, hi = pts[:, 1].min() - 2, pts[:, 1].max() + 2
    half = max(5.0, float(np.abs(pts[:, 0]).max()) + 2, (hi - lo) / 4)
    bev.set_xlim(-half, half), bev.set_ylim(lo, hi)
    bev.set_aspect("equal")
    bev.set_xlabel("x right (m)"), bev.set_ylabel("y forward (m)")
    bev.grid(alpha=0.3)
    bev.legend(fontsize=8)
    bev.set_title("answer frame (BEV)", fontsize=9)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def show(
    sample_id: str,
    data_dir: Path,
    world_dir: Path | None,
    version: str,
    out: Path | None,
    prediction: dict[str, Any] | None = None,
) -> Path:
    """Find a sample under ``data_dir/p3/*/samples.parquet`` and render it (trajectory from ``world_dir`` roots);
    ``prediction``: a predictions record of this sample, drawn beside the ground truth."""
    files = [Path(data_dir) / "p3" / s / "samples.parquet" for s in ("nuscenes", "navsim")]
    sample = find_sample(sample_id, files)
    answer = overlay(prediction, sample) if prediction is not None else None
    plan = answer.plan if answer is not None else None
    traj = plan_px = None
    if world_dir is not None:
        root = Path(world_dir) / sample.source
        if sample.source == "nuscenes":
            traj = nuscenes_trajectory_pixels(sample, root, version)
            plan_px = None if plan is None else nuscenes_trajectory_pixels(sample, root, version, plan)
        else:
            traj = navsim_trajectory_pixels(sample, root)
            plan_px = None if plan is None else navsim_trajectory_pixels(sample, root, plan)
    return render(sample, out or Path("reports") / "show" / f"{sample_id}.png", traj, answer, plan_px)
