"""Sample fixtures for tests: random small JPEG frames of the stored sizes and label-consistent fields."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from PIL import Image

from autodrive_p3.config import Params, load_params
from autodrive_p3.data.store import write_samples
from autodrive_p3.types import HISTORY, HORIZON, Sample

REPO_ROOT = Path(__file__).resolve().parents[1]

FRAME_SIZE = {"nuscenes": (448, 252), "navsim": (672, 168)}
N_FRAMES = {"nuscenes": 6, "navsim": 4}


def make_sample(root: Path, source: str = "nuscenes", index: int = 0, split: str = "train", seed: int = 0) -> Sample:
    """One sample whose frames are written under ``root`` (paths in the sample are relative to ``root``)."""
    rng = np.random.default_rng(seed * 1000 + index)
    w, h = FRAME_SIZE[source]
    frames = []
    for k in range(N_FRAMES[source]):
        rel = f"data/p3/{source}/frames/{source}-{split}-{index}_{k}.jpg"
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(rng.integers(0, 255, (h, w, 3), dtype=np.uint8)).save(root / rel, quality=70)
        frames.append(rel)
    speed = float(rng.uniform(0, 10))
    turn = float(rng.uniform(-0.3, 0.3))
    future = [(round(turn * (t + 1) ** 2, 2), round(speed * 0.5 * (t + 1), 2)) for t in range(HORIZON[source])]
    history = [(0.0, round(-speed * 0.5 * (HISTORY[source] - t), 2)) for t in range(HISTORY[source])]
    x1, y1 = float(rng.uniform(0, w / 2)), float(rng.uniform(0, h / 2))
    objs = [{"label": "car", "bbox_2d": (round(x1), round(y1), round(x1) + 40, round(y1) + 30), "action": "straight"}]
    return Sample(
        sample_id=f"{source}-{split}-{index}",
        source=source,
        split=split,
        scene=f"scene-{index // 4:04d}",
        frames=tuple(frames),
        image_size=(w, h),
        speed=speed,
        history=history,
        command="left" if turn < -0.1 else "right" if turn > 0.1 else "straight",
        future=future,
        key_objects=objs,
        ego_status=(speed, 0.0, 0.1, 0.0) if source == "navsim" else (),
        future_heading=tuple(0.0 for _ in range(HORIZON[source])) if source == "navsim" else (),
        think_perception="I see one car ahead." if index % 2 == 0 else "",
        think_prediction="The car keeps going." if index % 2 == 0 else "",
        think_planning="Keep the lane." if index % 2 == 0 else "",
        metric_ref=f"ref-{index}",
    )


def make_samples(root: Path, source: str = "nuscenes", n: int = 4, split: str = "train") -> list[Sample]:
    return [make_sample(root, source, i, split) for i in range(n)]


def tmp_params(tmp_path: Path, monkeypatch, **sections) -> Params:
    """Repo params with relative paths, run from ``tmp_path`` (so frame paths resolve) and a tmp MLflow store."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path}/mlflow.db")
    p = load_params(REPO_ROOT / "params.yaml")
    common = dataclasses.replace(p.common, data_dir="data", models_dir="models", reports_dir="reports")
    return dataclasses.replace(p, common=common, **sections)


def write_fixture(root: Path, n_train: int = 4, n_test: int = 2) -> None:
    """samples.parquet for both sources under ``root/data/p3``."""
    for source in ("nuscenes", "navsim"):
        samples = make_samples(root, source, n_train, "train") + make_samples(root, source, n_test, "test")
        write_samples(samples, root / "data" / "p3" / source / "samples.parquet")


def straight_case(token: str, speed: float) -> dict:
    """A p3-metric-case/1 dict: straight 8 m-wide road, no objects, ego at ``speed`` m/s; reference = keep speed."""
    dt = 0.5
    ref = [[speed * dt * k, 0.0, 0.0] for k in range(1, 9)]
    lane = [[-50, -4], [200, -4], [200, 4], [-50, 4]]
    return {
        "schema": "p3-metric-case/1",
        "token": token,
        "ego": {"x": 0.0, "y": 0.0, "heading": 0.0, "vx": speed, "vy": 0.0, "ax": 0.0, "ay": 0.0, "tire_angle": 0.0},
        "map": [{"id": "RB", "layer": "ROADBLOCK", "polygon": lane}, {"id": "L", "layer": "LANE", "polygon": lane}],
        "route_lane_ids": ["L"],
        "centerline": [[-50, 0, 0], [200, 0, 0]],
        "objects": [],
        "red_lights": [],
        "pdm_reference": ref,
        "human_trajectory": ref,
        "past_human": [[t, speed * t, 0, 0, speed, 0, 0, 0] for t in (-1.5, -1.0, -0.5, 0.0)],
    }


def write_occupancy(path: Path, records: list[dict]) -> None:
    """occupancy.parquet rows ``{metric_ref, valid, boxes}``, through the data package's writer (P3-03 contract)."""
    from autodrive_p3.data.occupancy import write_occupancy as write_rows

    write_rows(records, path)


def write_eval_fixture(root: Path) -> None:
    """Test-split side data for the fixture of :func:`write_fixture`: empty occupancy, straight-road cases."""
    from autodrive_p3.data.store import read_samples

    nus = [s for s in read_samples(root / "data/p3/nuscenes/samples.parquet") if s.split == "test"]
    write_occupancy(
        root / "data/p3/nuscenes/occupancy.parquet",
        [{"metric_ref": s.metric_ref, "valid": [True] * 6, "boxes": []} for s in nus],
    )
    nav = read_samples(root / "data/p3/navsim/samples.parquet")
    folder = root / "data/world/navsim/metric_cases"
    folder.mkdir(parents=True, exist_ok=True)
    import json

    (folder / "test.jsonl").write_text(
        "".join(json.dumps(straight_case(s.metric_ref, s.ego_status[0])) + "\n" for s in nav if s.split == "test")
    )
