"""nuScenes open-loop planning metrics: L2 and box collision, in the ST-P3 and UniAD conventions, vectorised.

Re-implemented from the description in ``docs/metrics.md`` §1 (no reference code copied):

* **Frame.** ``pred`` and ``gt`` are float (N, 6, 2) waypoints at 0.5 s in the current LIDAR_TOP frame (x right,
  y forward, metres) = the answer frame; ``gt`` is the future LIDAR_TOP origins (docs/metrics.md §1.1).
* **L2** per sample and step: ``sqrt(sum_xy((p - g)^2 * mask))`` (UniAD's masking: an invalid step contributes 0
  but the sample still counts), summed over samples and divided by N.
* **Collision** (``obj_box_col``): an axis-aligned ego box (W 1.85 m, L 4.084 m, centre 0.5 m ahead of the
  waypoint, no heading) is translated to each waypoint; the step collides if any of its cells is occupied. Steps
  where the GT trajectory already collides, and masked steps, are not counted; the denominator is still N.
* **Layout.** ST-P3: rows = forward, cols = left, i.e. ``(row_m, col_m) = (y, -x)``; UniAD: rows = forward,
  cols = right, ``(y, x)``. The occupancy must be laid out for the convention used: :func:`rasterize` (in
  :mod:`autodrive_p3.metrics.occupancy`) builds it from the stored future boxes for either convention.
* **Horizon.** ``convention="stp3"``: the value at t s is the mean of the per-step values of steps 1..2t;
  ``"uniad"``: the per-step value at step 2t.

The ego-footprint pixel set reproduces ``skimage.draw.polygon`` (scikit-image is not a dependency): the integer
pixels of the bounding box ``[int(max(0, min)), ceil(max)]`` on each axis that the closed-polygon test of
scikit-image's ``point_in_polygon`` (O'Rourke's crossing test; inside, on an edge or on a vertex within 1e-12
all count) accepts. For the ego box that is rows 97..104 x cols 98..101 (32 cells), centred at row/col 100.
Cell indices are ``int32(m / 0.5 + offset)`` (truncation toward zero after adding the offsets) clipped to
[0, 199], exactly as the reference classes do, so an off-grid box is tested on the border cells.

Example:
    >>> import numpy as np
    >>> gt = np.stack([np.zeros(6), np.arange(1, 7) * 2.0], -1)[None]   # 2 m per step straight ahead
    >>> occ = np.zeros((1, 6, 200, 200), bool)
    >>> occ[0, :, 110:112, 100] = True                                   # 5..6 m ahead, on the centre column
    >>> r = evaluate(gt + [3.0, 0.0], gt, occ, convention="uniad")        # 3 m to the right: clear
    >>> round(r["l2_3s"], 6), r["collision_3s"]
    (3.0, 0.0)
    >>> evaluate(np.zeros_like(gt), gt, occ, convention="uniad")["collision_per_step"].tolist()
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    >>> r = evaluate(gt * 0 + [0, 5.0], gt, occ, convention="uniad")  # parked 5 m ahead, on the obstacle
    >>> r["collision_per_step"].tolist(), r["gt_collision_per_step"].tolist()  # steps 2-3: GT collides too
    ([1.0, 0.0, 0.0, 1.0, 1.0, 1.0], [0.0, 1.0, 1.0, 0.0, 0.0, 0.0])
"""

from __future__ import annotations

from typing import Literal

import numpy as np

Convention = Literal["stp3", "uniad"]
CONVENTIONS = ("stp3", "uniad")

# Grid and ego box shared by ST-P3, UniAD and VAD (docs/metrics.md §1.3).
DX = 0.5  # m per cell
BX = -50.0 + DX / 2  # centre of cell 0, m
GRID = 200  # cells per side: [-50, 50) m
EGO_WIDTH = 1.85  # m
EGO_LENGTH = 4.084  # m
EGO_FORWARD_SHIFT = 0.5  # m, box centre ahead of the waypoint
N_STEPS = 6  # 0.5 s steps, 3 s
HORIZONS_S = (1, 2, 3)


def polygon_pixels(rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Integer pixels (rr, cc) inside or on a polygon with float vertices: ``skimage.draw.polygon(rows, cols)``.

    >>> rr, cc = polygon_pixels(np.array([1.0, 1.0, 3.0, 3.0]), np.array([1.0, 2.5, 2.5, 1.0]))
    >>> list(zip(rr.tolist(), cc.tolist()))
    [(1, 1), (1, 2), (2, 1), (2, 2), (3, 1), (3, 2)]
    """
    r = np.asarray(rows, dtype=float)
    c = np.asarray(cols, dtype=float)
    r_grid = np.arange(int(max(0, r.min())), int(np.ceil(r.max())) + 1)
    c_grid = np.arange(int(max(0, c.min())), int(np.ceil(c.max())) + 1)
    pr, pc = (a.ravel().astype(float) for a in np.meshgrid(r_grid, c_grid, indexing="ij"))
    # Crossing test in skimage's convention: x = column, y = row, ray towards +x.
    x0 = c[None, :] - pc[:, None]
    y0 = r[None, :] - pr[:, None]
    x1 = np.roll(x0, 1, axis=1)  # previous vertex of each edge (i-1, i), the last vertex first
    y1 = np.roll(y0, 1, axis=1)
    eps = 1e-12
    vertex = ((np.abs(x0) < eps) & (np.abs(y0) < eps)).any(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = (x0 * y1 - x1 * y0) / (y1 - y0)
    r_cross = (((y0 > 0) != (y1 > 0)) & (cross > 0)).sum(axis=1)
    l_cross = (((y0 < 0) != (y1 < 0)) & (cross < 0)).sum(axis=1)
    inside = vertex | ((r_cross & 1) != (l_cross & 1)) | (r_cross & 1).astype(bool)
    return pr[inside].astype(np.intp), pc[inside].astype(np.intp)


def ego_footprint() -> tuple[np.ndarray, np.ndarray]:
    """Cell offsets (rr, cc) of the ego box at the grid origin: rows from forward, cols from lateral."""
    h, w, s = EGO_LENGTH / 2, EGO_WIDTH / 2, EGO_FORWARD_SHIFT
    pts = np.array([[-h + s, w], [h + s, w], [h + s, -w], [-h + s, -w]])  # (forward, lateral) m
    pts = (pts - BX) / DX
    return polygon_pixels(pts[:, 0], pts[:, 1])


_RR, _CC = ego_footprint()


def to_row_col(traj: np.ndarray, convention: Convention) -> tuple[np.ndarray, np.ndarray]:
    """float[..., 2] (x right, y forward) -> (row_m, col_m) of the convention's grid layout."""
    if convention == "stp3":
        return traj[..., 1], -traj[..., 0]
    if convention == "uniad":
        return traj[..., 1], traj[..., 0]
    raise ValueError(f"convention: expected one of {CONVENTIONS}, got {convention!r}")


def box_collision(traj: np.ndarray, occupancy: np.ndarray, convention: Convention) -> np.ndarray:
    """bool (N, T): the ego box at waypoint t of ``traj`` (N, T, 2) overlaps ``occupancy[n, t]`` (N, T, 200, 200)."""
    row_m, col_m = to_row_col(np.asarray(traj, dtype=np.float64), convention)
    r = _cell(row_m[..., None] / DX + _RR)  # (N, T, K)
    c = _cell(col_m[..., None] / DX + _CC)
    n, t = row_m.shape
    flat = occupancy.reshape(n * t, GRID * GRID)
    cells = r.reshape(n * t, -1) * GRID + c.reshape(n * t, -1)
    return np.take_along_axis(flat, cells, axis=1).any(axis=1).reshape(n, t)


def _cell(v: np.ndarray) -> np.ndarray:
    # int32 truncation toward zero, then clip to the grid; pre-clipping the float to [-1, GRID] keeps huge values
    # from overflowing int32 and changes no in-range result.
    return np.clip(np.clip(v, -1.0, GRID).astype(np.int32), 0, GRID - 1)


MAX_COORD_M = 1e4  # no 3 s plan leaves a 10 km radius (the parser's bound too)


def trajectory_problem(traj: np.ndarray) -> str | None:
    """Why a predicted (6, 2) trajectory cannot be scored (non-finite or absurd values), or None.

    >>> trajectory_problem(np.array([[0.0, np.nan]] * 6)), trajectory_problem(np.zeros((6, 2)))
    ('non-finite coordinate', None)
    """
    if not np.isfinite(traj).all():
        return "non-finite coordinate"
    if np.abs(traj).max(initial=0.0) > MAX_COORD_M:
        return f"|coordinate| above {MAX_COORD_M:g} m"
    return None


def l2_per_step(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """float (..., T): Euclidean error per waypoint over x, y (masked steps give 0). The planning reward uses it."""
    d2 = (np.asarray(pred, dtype=np.float64)[..., :2] - np.asarray(gt, dtype=np.float64)[..., :2]) ** 2
    if mask is not None:
        d2 = d2 * np.asarray(mask, dtype=np.float64)[..., None]
    return np.sqrt(d2.sum(axis=-1))


def horizon_values(per_step: np.ndarray, convention: Convention) -> dict[int, float]:
    """{1: v, 2: v, 3: v} from 6 per-step values: mean of steps <= 2t (stp3) or the value at 2t (uniad)."""
    if convention == "stp3":
        return {t: float(per_step[: 2 * t].mean()) for t in HORIZONS_S}
    if convention == "uniad":
        return {t: float(per_step[2 * t - 1]) for t in HORIZONS_S}
    raise ValueError(f"convention: expected one of {CONVENTIONS}, got {convention!r}")


def evaluate(
    pred: np.ndarray,
    gt: np.ndarray,
    occupancy: np.ndarray,
    mask: np.ndarray | None = None,
    convention: Convention = "stp3",
) -> dict:
    """L2 (m) and collision rate (fraction) at 1, 2, 3 s, plus the per-step arrays.

    Args:
        pred, gt: float (N, 6, 2), LIDAR_TOP frame (x right, y forward), metres.
        occupancy: bool (N, 6, 200, 200) in the convention's layout (``rasterize(..., convention)``).
        mask: bool (N, 6), True where the GT step exists; None = all valid.
        convention: "stp3" (mean over steps <= t) or "uniad" (value at t).

    Returns:
        ``l2_1s, l2_2s, l2_3s, collision_1s, collision_2s, collision_3s`` (floats), ``l2_per_step``,
        ``collision_per_step``, ``gt_collision_per_step`` (float (6,) arrays: sums over samples / N),
        ``n_samples`` (scored), ``n_rejected`` and ``rejected`` (sample index -> reason: non-finite or absurd).
    """
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    n = pred.shape[0]
    if pred.shape != (n, N_STEPS, 2) or gt.shape != pred.shape:
        raise ValueError(f"pred and gt: expected (N, {N_STEPS}, 2), got {pred.shape} and {gt.shape}")
    if occupancy.shape != (n, N_STEPS, GRID, GRID):
        raise ValueError(f"occupancy: expected ({n}, {N_STEPS}, {GRID}, {GRID}), got {occupancy.shape}")
    if mask is not None and np.shape(mask) != (n, N_STEPS):
        raise ValueError(f"mask: expected ({n}, {N_STEPS}), got {np.shape(mask)}")
    if n == 0:
        raise ValueError("no samples to evaluate")
    # Predictions are model output: a non-finite or absurd one (beyond MAX_COORD_M) is rejected with its reason
    # and left out of every mean (``n_samples`` counts the scored ones); evaluation replaces unparsable answers by
    # its fallback before calling this, so only direct callers meet it.
    rejected = {i: why for i, why in enumerate(map(trajectory_problem, pred)) if why}
    if rejected:
        keep = np.array([i not in rejected for i in range(n)])
        if not keep.any():
            raise ValueError(f"no valid prediction to evaluate: all {n} rejected ({next(iter(rejected.values()))})")
        kept_mask = None if mask is None else np.asarray(mask, dtype=bool)[keep]
        out = evaluate(pred[keep], gt[keep], occupancy[keep], kept_mask, convention)
        out["n_rejected"], out["rejected"] = len(rejected), rejected
        return out
    occupancy = occupancy.astype(bool, copy=False)
    l2 = l2_per_step(pred, gt, mask)
    gt_col = box_collision(gt, occupancy, convention)
    excluded = gt_col if mask is None else gt_col | ~np.asarray(mask, dtype=bool)
    col = box_collision(pred, occupancy, convention) & ~excluded
    l2_steps = l2.sum(axis=0) / n
    col_steps = col.sum(axis=0) / n
    out: dict = {}
    for t, v in horizon_values(l2_steps, convention).items():
        out[f"l2_{t}s"] = v
    for t, v in horizon_values(col_steps, convention).items():
        out[f"collision_{t}s"] = v
    out["l2_per_step"] = l2_steps
    out["collision_per_step"] = col_steps
    out["gt_collision_per_step"] = gt_col.sum(axis=0) / n
    out["n_samples"] = n
    out["n_rejected"], out["rejected"] = 0, {}
    return out


def evaluate_loop(pred, gt, occupancy, mask=None, convention: Convention = "stp3") -> dict:
    """Per-sample, per-step reference loop of :func:`evaluate` (for tests: loop == vectorised)."""
    n = len(pred)
    l2_sum = np.zeros(N_STEPS)
    col_sum = np.zeros(N_STEPS)
    for i in range(n):
        for t in range(N_STEPS):
            valid = True if mask is None else bool(mask[i][t])
            dx, dy = pred[i][t][0] - gt[i][t][0], pred[i][t][1] - gt[i][t][1]
            l2_sum[t] += float(np.sqrt(dx * dx + dy * dy)) if valid else 0.0
            hit = {}
            for name, traj in (("gt", gt[i][t]), ("pred", pred[i][t])):
                row_m, col_m = to_row_col(np.asarray(traj, dtype=np.float64), convention)
                hit[name] = False
                for rr, cc in zip(_RR, _CC, strict=True):
                    r = min(max(int(np.int32(row_m / DX + rr)), 0), GRID - 1)
                    c = min(max(int(np.int32(col_m / DX + cc)), 0), GRID - 1)
                    hit[name] = hit[name] or bool(occupancy[i][t][r][c])
            col_sum[t] += hit["pred"] and not hit["gt"] and valid
    out = {}
    for t, v in horizon_values(l2_sum / n, convention).items():
        out[f"l2_{t}s"] = v
    for t, v in horizon_values(col_sum / n, convention).items():
        out[f"collision_{t}s"] = v
    out["l2_per_step"] = l2_sum / n
    out["collision_per_step"] = col_sum / n
    return out
