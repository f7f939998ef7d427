"""Collision ground truth: stored future boxes -> the (N, 6, 200, 200) BEV occupancy of each convention.

Input is ``data/p3/nuscenes/occupancy.parquet`` (written by the data build): one row per sample with
``metric_ref`` (nuScenes sample token), ``valid`` (6 bools: future key frame t = 1..6 exists) and ``boxes``
(future boxes, t = 1..6, in the *current* LIDAR_TOP frame: centre x right / y forward in metres, yaw CCW from +x,
length along the heading, width, full nuScenes category, ``seen``).

Rasterisation (docs/metrics.md §1.4): the 4 bottom corners of each box -> cell ``round((p + 50) / 0.5)`` (numpy's
round, as the references) -> ``cv2.fillPoly`` with the point (col, row), one call per box.

* **UniAD** (``convention="uniad"``): rows = forward (y), cols = right (x); the 7 vehicle detection classes of
  mmdet3d's nuScenes name mapping (car, bus, construction vehicle, bicycle, motorcycle, truck, trailer); pedestrians
  and ``vehicle.emergency.*`` excluded; no visibility filter.
* **ST-P3** (``convention="stp3"``): rows = forward, cols = left (-x); every ``vehicle.*`` and ``human.*``
  category (vehicle OR pedestrian map); only instances already *seen* (visibility != '1') in the 3 past / present
  key frames.

Deliberate difference from ST-P3: ST-P3 rasterises each future frame in its own ego frame and warps it into the
present frame with a nearest-neighbour ``grid_sample``; we rasterise the future boxes directly in the current frame
(as UniAD does). The two agree up to the resampling of cell borders (at most about one cell along box edges);
the direct raster is exact where the warp is an approximation.

Example:
    >>> box = {"step": 1, "x": 0.0, "y": 10.0, "yaw": 1.5707963, "length": 4.0, "width": 2.0,
    ...        "category": "vehicle.car", "seen": True}
    >>> grid = rasterize_frame([box], "uniad")
    >>> int(grid.sum()), bool(grid[120, 100])        # 10 m ahead: row 120; centre column 100
    (45, True)
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import cv2
import numpy as np

from autodrive_p3.boxes import box_corners
from autodrive_p3.metrics.open_loop import CONVENTIONS, DX, GRID, N_STEPS, Convention

# mmdet3d NuScenesDataset.NameMapping keys that map to a detection class, minus the non-vehicles.
UNIAD_CATEGORIES = frozenset(
    {
        "vehicle.car",
        "vehicle.bus.bendy",
        "vehicle.bus.rigid",
        "vehicle.construction",
        "vehicle.bicycle",
        "vehicle.motorcycle",
        "vehicle.truck",
        "vehicle.trailer",
    }
)
OCCUPANCY_COLUMNS = ("metric_ref", "valid", "boxes")


def keeps(category: str, seen: bool, convention: Convention) -> bool:
    """Whether a future box is part of the convention's occupancy.

    >>> keeps("human.pedestrian.adult", True, "stp3"), keeps("human.pedestrian.adult", True, "uniad")
    (True, False)
    >>> keeps("vehicle.car", False, "stp3"), keeps("vehicle.emergency.police", True, "uniad")
    (False, False)
    """
    if convention == "uniad":
        return category in UNIAD_CATEGORIES
    if convention == "stp3":
        return seen and ("vehicle" in category or "human" in category)
    raise ValueError(f"convention: expected one of {CONVENTIONS}, got {convention!r}")


def corner_cells(corners: np.ndarray, convention: Convention) -> np.ndarray:
    """int32 (..., 4, 2) cv2 points (col, row) of corners (x right, y forward) in the convention's layout."""
    row = corners[..., 1]
    col = -corners[..., 0] if convention == "stp3" else corners[..., 0]
    return np.round(np.stack([col, row], axis=-1) / DX + GRID / 2).astype(np.int32)


def rasterize_frame(boxes: Iterable[Mapping[str, Any]], convention: Convention) -> np.ndarray:
    """bool (200, 200) occupancy of one future frame from box records (the ``step`` field is ignored)."""
    kept = [b for b in boxes if keeps(b["category"], bool(b["seen"]), convention)]
    grid = np.zeros((GRID, GRID), np.uint8)
    if kept:
        fields = {k: [b[k] for b in kept] for k in ("x", "y", "yaw", "length", "width")}
        for pts in corner_cells(box_corners(**fields), convention):
            cv2.fillPoly(grid, [pts.reshape(-1, 1, 2)], 1)
    return grid.astype(bool)


def rasterize(records: Sequence[Mapping[str, Any]], convention: Convention) -> tuple[np.ndarray, np.ndarray]:
    """(occupancy bool (N, 6, 200, 200), valid bool (N, 6)) from occupancy records (dicts of the Parquet rows)."""
    n = len(records)
    occ = np.zeros((n, N_STEPS, GRID, GRID), bool)
    valid = np.zeros((n, N_STEPS), bool)
    for i, rec in enumerate(records):
        v = list(rec["valid"])
        if len(v) != N_STEPS:
            raise ValueError(f"occupancy record {rec.get('metric_ref')!r}: valid: expected {N_STEPS}, got {len(v)}")
        valid[i] = v
        by_step: dict[int, list] = {}
        for b in rec["boxes"]:
            step = int(b["step"])
            if not 1 <= step <= N_STEPS:
                raise ValueError(f"occupancy record {rec.get('metric_ref')!r}: box step {step} not in 1..{N_STEPS}")
            by_step.setdefault(step, []).append(b)
        for step, boxes in by_step.items():
            occ[i, step - 1] = rasterize_frame(boxes, convention)
    return occ, valid
