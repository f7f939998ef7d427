"""nuScenes open-loop planning metrics as reported: L2 (m) and collision rate (%) at 1 / 2 / 3 s and their average.

The one nuScenes scorer behind both the evaluate stage and ``autodrive-p3 score nuscenes`` (both reach it through
:func:`autodrive_p3.evaluation.scoring.nuscenes_metrics`). Its rules (docs/metrics.md §1.5):

* every sample is scored, in both conventions, with the occupancy's ``valid`` mask: an invalid future step adds 0
  to L2 and never collides, and the sample still counts in the denominator;
* the caller plans an unparsable answer with the constant-velocity fallback before it gets here, so every sample
  has a trajectory (that is :func:`autodrive_p3.evaluation.scoring.score_answer`'s job, not this pure function's);
* keys are ``<convention>/l2_<t>s``, ``<convention>/l2_avg``, ``<convention>/collision_<t>s`` (percent) and
  ``<convention>/collision_avg``.

Example:
    >>> import numpy as np
    >>> gt = np.stack([np.zeros(6), np.arange(1, 7) * 2.0], -1)[None]    # 2 m per step straight ahead
    >>> occ, valid = np.zeros((1, 6, 200, 200), bool), np.ones((1, 6), bool)
    >>> m = open_loop_metrics(gt + [1.0, 0.0], gt, occ, valid, "uniad")  # 1 m to the right, nothing to hit
    >>> m["uniad/l2_avg"], m["uniad/collision_3s"]
    (1.0, 0.0)
"""

from __future__ import annotations

import numpy as np

from autodrive_p3.metrics.open_loop import HORIZONS_S, Convention, evaluate


def open_loop_metrics(
    pred: np.ndarray, gt: np.ndarray, occupancy: np.ndarray, valid: np.ndarray, convention: Convention
) -> dict[str, float]:
    """The reported L2 / collision figures of one convention.

    Args:
        pred, gt: float (N, 6, 2) answer-frame waypoints (x right, y forward, metres), 0.5 s apart.
        occupancy: bool (N, 6, 200, 200) in the convention's layout (``metrics.occupancy.rasterize``).
        valid: bool (N, 6), True where the ground-truth future step exists.
        convention: "stp3" or "uniad" (how a horizon's value is read off the per-step values).
    """
    r = evaluate(pred, gt, occupancy, mask=valid, convention=convention)
    out: dict[str, float] = {}
    for kind, scale in (("l2", 1.0), ("collision", 100.0)):
        vals = [r[f"{kind}_{t}s"] * scale for t in HORIZONS_S]
        for t, v in zip(HORIZONS_S, vals, strict=True):
            out[f"{convention}/{kind}_{t}s"] = float(v)
        out[f"{convention}/{kind}_avg"] = float(np.mean(vals))
    return out
