"""Pure per-sample scores: the P3-GRPO rewards and the evaluation's perception / prediction scores (one code).

Semantics follow the paper's reward section and the authors' public release (shared/reference/paper-notes.md):

* **Matching** (:func:`autodrive_p3.boxes.match`): Hungarian assignment (``scipy.optimize.linear_sum_assignment``)
  on ``1 - IoU`` over all predicted x ground-truth boxes; an assigned pair is a true positive only if
  ``IoU >= iou_threshold``. A degenerate box (x2 <= x1 or y2 <= y1) has IoU 0 with everything, so it never
  matches. Labels are not used.
* **Detection term** (= the perception reward): ``IoU_avg * (0.5 P + 0.5 R)`` with IoU_avg the mean IoU of the
  true positives, P = TP / |pred|, R = TP / |gt|; 1.0 when both sides are empty, 0.0 when exactly one is.
* **Prediction**: ``(sum_TP IoU * [action_pred == action_gt]) / (sum_TP IoU) * detection term`` (actions compared
  case-insensitively, whitespace stripped); 1.0 when both sides are empty, 0.0 when exactly one is or no TP.
* **Planning**: ``2 / (1 + exp(clip(L2, 0, l2_max)))`` with L2 the mean Euclidean error over the waypoints
  (x, y only), computed with the same function the open-loop metric reports (``metrics.open_loop.l2_per_step``).

Example:
    >>> perception_score([(0, 0, 10, 10)], [(0, 0, 10, 10)])
    1.0
    >>> round(perception_score([(0, 0, 10, 10), (50, 50, 60, 60)], [(0, 0, 10, 10)]), 6)   # one false positive
    0.75
    >>> prediction_score([(0, 0, 10, 10)], ["Stop"], [(0, 0, 10, 10)], ["stop"])
    1.0
    >>> round(planning_score([(0.0, 1.0)], [(0.0, 2.0)], l2_max=5.0), 6)               # 1 m off
    0.537883
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from autodrive_p3.boxes import DEFAULT_IOU_THRESHOLD, Box, match
from autodrive_p3.metrics.open_loop import l2_per_step

# L2_max: the paper gives no value and the authors released no nuScenes code. 5 m puts the floor at
# 2 / (1 + e^5) = 0.013 (1.3 % of a perfect plan): every error a trained planner makes (nuScenes L2 ~ 0.3-3 m)
# keeps a gradient, and only absurd trajectories are flattened together; it also bounds exp().
DEFAULT_L2_MAX = 5.0


def _detection(n_pred: int, n_gt: int, ious: np.ndarray) -> float:
    if len(ious) == 0:
        return 0.0
    tp = len(ious)
    return float(ious.sum() / tp * (0.5 * tp / n_pred + 0.5 * tp / n_gt))


def perception_score(pred: Sequence[Box], gt: Sequence[Box], iou_threshold: float = DEFAULT_IOU_THRESHOLD) -> float:
    """The perception reward of one answer: IoU_avg * (0.5 P + 0.5 R), in [0, 1]."""
    if not len(pred) and not len(gt):
        return 1.0
    if not len(pred) or not len(gt):
        return 0.0
    _, _, ious = match(pred, gt, iou_threshold)
    return _detection(len(pred), len(gt), ious)


def prediction_score(
    pred: Sequence[Box],
    pred_actions: Sequence[str],
    gt: Sequence[Box],
    gt_actions: Sequence[str],
    iou_threshold: float = DEFAULT_IOU_THRESHOLD,
) -> float:
    """The prediction reward of one answer: IoU-weighted action accuracy x detection term, in [0, 1]."""
    if not len(pred) and not len(gt):
        return 1.0
    if not len(pred) or not len(gt):
        return 0.0
    rows, cols, ious = match(pred, gt, iou_threshold)
    if len(ious) == 0:
        return 0.0
    same = np.array(
        [pred_actions[i].strip().lower() == gt_actions[j].strip().lower() for i, j in zip(rows, cols, strict=True)]
    )
    accuracy = float((ious * same).sum() / ious.sum())
    return accuracy * _detection(len(pred), len(gt), ious)


def planning_score(pred: Sequence[Sequence[float]], gt: Sequence[Sequence[float]], l2_max: float) -> float:
    """The planning reward of one trajectory: 2 / (1 + exp(clip(mean L2, 0, l2_max))), in (0, 1]."""
    pred_a, gt_a = np.asarray(pred, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    if pred_a.shape[0] != gt_a.shape[0]:
        raise ValueError(f"planning: {pred_a.shape[0]} predicted waypoints for {gt_a.shape[0]} ground-truth ones")
    return float(planning_scores(pred_a[None], gt_a[None], l2_max)[0])


def planning_scores(pred: np.ndarray, gt: np.ndarray, l2_max: float) -> np.ndarray:
    """Vectorised :func:`planning_score`: float (B, T, >=2) x2 -> float (B,)."""
    l2 = l2_per_step(pred, gt).mean(axis=-1)
    return 2.0 / (1.0 + np.exp(np.clip(l2, 0.0, l2_max)))
