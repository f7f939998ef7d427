"""``autodrive-p3 show SAMPLE_ID``: one PNG with a sample's frames, key-object boxes and labels, the GT trajectory
projected on the last (front) frame, and a bird's-eye view of history and future in the answer frame.

The trajectory projection needs the camera calibration, which samples do not store: it is read from the dataset
root the sample was built from (nuScenes: CAM_FRONT and LIDAR_TOP of the sample token through the devkit; NAVSIM:
CAM_F0 of the frame with that token in the logs). Waypoints are drawn on the ground plane; without a root the
image panel shows the boxes only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from autodrive_p3.data.store import read_samples
from autodrive_p3.frames import answer_to_navsim
from autodrive_p3.types import Sample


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


def nuscenes_trajectory_pixels(sample: Sample, dataroot: Path, version: str) -> np.ndarray:
    """float[N, 2] pixels (448x252 space) of the GT future on the ground, seen by the last CAM_FRONT frame."""
    from autodrive_p3.data.nuscenes import IMAGE_SIZE, _sensor_to_global, open_nuscenes

    nusc = open_nuscenes(dataroot, version)
    rec = nusc.get("sample", sample.metric_ref)
    lidar = nusc.get("sample_data", rec["data"]["LIDAR_TOP"])
    cam = nusc.get("sample_data", rec["data"]["CAM_FRONT"])
    cs_l = nusc.get("calibrated_sensor", lidar["calibrated_sensor_token"])
    cs_c = nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])
    pts = np.array([[x, y, -cs_l["translation"][2], 1.0] for x, y in sample.future]).T  # ground below the lidar
    pts_cam = (np.linalg.inv(_sensor_to_global(nusc, cam)) @ _sensor_to_global(nusc, lidar) @ pts)[:3]
    uv = _project(np.asarray(cs_c["camera_intrinsic"]), pts_cam)
    return uv * [IMAGE_SIZE[0] / cam["width"], IMAGE_SIZE[1] / cam["height"]]


def navsim_trajectory_pixels(sample: Sample, root: Path) -> np.ndarray:
    """float[N, 2] pixels (stitched 672x168 space) of the GT future on the ground, seen by CAM_F0."""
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
            ego = answer_to_navsim(np.asarray(sample.future))
            pts = np.vstack([ego.T, np.zeros(len(ego)), np.ones(len(ego))])
            uv = _project(k, (e2c @ pts)[:3])
            left, top = st.crops["CAM_F0"][:2]
            return np.column_stack([(uv[:, 0] - left + st.offsets["CAM_F0"]) * st.sx, (uv[:, 1] - top) * st.sy])
    raise KeyError(f"token {sample.metric_ref!r} not found in {root / 'navsim_logs'}")


def render(sample: Sample, out: Path, trajectory_px: np.ndarray | None = None) -> Path:
    """Write the PNG and return its path."""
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
    if trajectory_px is not None and len(trajectory_px):
        main.plot(trajectory_px[:, 0], trajectory_px[:, 1], "o-", color="red", ms=4, lw=1.5, label="GT future")
        main.legend(loc="lower right", fontsize=8)
    main.set_title(f"{sample.sample_id} ({sample.source}, {sample.split}): command {sample.command}, "
                   f"speed {sample.speed:.1f} m/s", fontsize=9)  # fmt: skip
    main.axis("off")
    bev = fig.add_subplot(grid[1, max(1, n - 2) :])
    hist, fut = np.asarray(sample.history), np.asarray(sample.future)
    bev.plot(hist[:, 0], hist[:, 1], "o-", color="gray", ms=3, label="history")
    bev.plot(fut[:, 0], fut[:, 1], "o-", color="red", ms=3, label="GT future")
    bev.add_patch(plt.Rectangle((-0.925, -1.5), 1.85, 4.084, color="tab:blue", alpha=0.6))
    pts = np.vstack([hist, fut, [[0.0, -3.0], [0.0, 5.0]]])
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


def show(sample_id: str, data_dir: Path, world_dir: Path | None, version: str, out: Path | None) -> Path:
    """Find a sample under ``data_dir/p3/*/samples.parquet`` and render it (trajectory from ``world_dir`` roots)."""
    files = [Path(data_dir) / "p3" / s / "samples.parquet" for s in ("nuscenes", "navsim")]
    sample = find_sample(sample_id, files)
    traj = None
    if world_dir is not None:
        root = Path(world_dir) / sample.source
        if sample.source == "nuscenes":
            traj = nuscenes_trajectory_pixels(sample, root, version)
        else:
            traj = navsim_trajectory_pixels(sample, root)
    return render(sample, out or Path("reports") / "show" / f"{sample_id}.png", traj)
