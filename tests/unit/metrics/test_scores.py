"""Pure scores (``metrics.scores``, the rewards' terms) and the box matching under them (``boxes``): IoU,
Hungarian matching, perception / prediction / planning, table cases + invariants."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest

from autodrive_p3.boxes import iou_matrix, match
from autodrive_p3.metrics.scores import (
    perception_score,
    planning_score,
    planning_scores,
    prediction_score,
)

A = (0.0, 0.0, 10.0, 10.0)
B = (100.0, 100.0, 120.0, 130.0)
A_SHIFT = (2.0, 0.0, 12.0, 10.0)  # IoU with A = 80 / 120 = 2/3
A_FAR = (6.0, 0.0, 16.0, 10.0)  # IoU with A = 40 / 160 = 0.25 (below 0.5)
B_SHIFT = (102.0, 100.0, 122.0, 130.0)  # IoU with B = 540 / 660 = 9/11

IOU_CASES = [
    # identical boxes
    (A, A, 1.0),
    # disjoint boxes
    (A, B, 0.0),
    # half-width shift
    (A, A_SHIFT, 2 / 3),
    # touching edges: zero area overlap
    (A, (10.0, 0.0, 20.0, 10.0), 0.0),
    # contained box: 25 / 100
    (A, (0.0, 0.0, 5.0, 5.0), 0.25),
    # degenerate predicted box (x2 < x1) never overlaps
    ((10.0, 0.0, 0.0, 10.0), A, 0.0),
    # zero-height box
    ((0.0, 5.0, 10.0, 5.0), A, 0.0),
]


@pytest.mark.parametrize(("p", "g", "iou"), IOU_CASES)
def test_iou(p, g, iou):
    assert iou_matrix([p], [g])[0, 0] == pytest.approx(iou)
    assert iou_matrix([g], [p])[0, 0] == pytest.approx(iou)  # symmetric


PERCEPTION_CASES = [
    # both empty: nothing to see, nothing claimed
    ([], [], 1.0),
    # nothing predicted, something there
    ([], [A], 0.0),
    # hallucinated object on an empty scene
    ([A], [], 0.0),
    # perfect
    ([A, B], [A, B], 1.0),
    # perfect, order does not matter
    ([B, A], [A, B], 1.0),
    # one false positive: P = 1/2, R = 1
    ([A, B], [A], 0.75),
    # one miss: P = 1, R = 1/2
    ([A], [A, B], 0.75),
    # a match at IoU 2/3: IoU_avg 2/3, P = R = 1
    ([A_SHIFT], [A], 2 / 3),
    # below the 0.5 threshold: no true positive
    ([A_FAR], [A], 0.0),
    # a degenerate box never matches (P = 1/2)
    ([A, (20.0, 20.0, 10.0, 30.0)], [A], 0.75),
    # mean IoU over true positives: (1 + 9/11) / 2, P = R = 1
    ([A, B_SHIFT], [A, B], (1 + 9 / 11) / 2),
]


@pytest.mark.parametrize(("pred", "gt", "score"), PERCEPTION_CASES)
def test_perception(pred, gt, score):
    assert perception_score(pred, gt) == pytest.approx(score)


def test_hungarian_is_optimal_not_greedy():
    # greedy on the best pair would take (p0, g1) at IoU 0.9 and leave p1 unmatched; Hungarian maximises the sum
    g0, g1 = (0.0, 0.0, 10.0, 10.0), (1.0, 0.0, 11.0, 10.0)
    p0, p1 = (1.0, 0.0, 11.0, 10.0), (0.0, 0.0, 10.0, 10.0)
    rows, cols, ious = match([p0, p1], [g0, g1])
    assert sorted(zip(rows.tolist(), cols.tolist(), strict=True)) == [(0, 1), (1, 0)]
    assert ious == pytest.approx([1.0, 1.0])


def test_threshold_is_a_parameter():
    # IoU 0.25 is a true positive at threshold 0.2
    assert perception_score([A_FAR], [A], iou_threshold=0.2) == pytest.approx(0.25)
    # ... in the prediction score too (mutmut survivor: the threshold was not passed on to the matching)
    assert prediction_score([A_FAR], ["stop"], [A], ["stop"], iou_threshold=0.2) == pytest.approx(0.25)


# The true-positive boundary IoU >= 0.5 through both scores. A = 10 x 10; the predicted box keeps A's width, so
# IoU = height / 10 and a TP scores IoU * (0.5 P + 0.5 R) = IoU (perception), IoU (prediction, same action).
IOU_BOUNDARY = [
    ((0.0, 0.0, 10.0, 4.99), 0.0),  # IoU 0.499: just below the threshold, no TP
    ((0.0, 0.0, 10.0, 5.0), 0.5),  # IoU 0.5 exactly: a TP (>=, not >)
    ((0.0, 0.0, 10.0, 5.01), 0.501),  # IoU 0.501: just above
]


@pytest.mark.parametrize(("pred", "score"), IOU_BOUNDARY)
def test_iou_threshold_boundary(pred, score):
    assert perception_score([pred], [A]) == pytest.approx(score)
    assert prediction_score([pred], ["stop"], [A], ["stop"]) == pytest.approx(score)


PREDICTION_CASES = [
    # both empty
    ([], [], [], [], 1.0),
    # one side empty
    ([A], ["stop"], [], [], 0.0),
    # correct action, perfect box
    ([A], ["stop"], [A], ["stop"], 1.0),
    # case and whitespace do not matter
    ([A], [" Stop "], [A], ["stop"], 1.0),
    # wrong action
    ([A], ["left"], [A], ["stop"], 0.0),
    # one right (IoU 1), one wrong (IoU r = 9/11): accuracy 1 / (1 + r) x detection (1 + r) / 2 = 0.5
    ([A, B_SHIFT], ["stop", "left"], [A, B], ["stop", "right"], 0.5),
    # no true positive: 0 even with the right action
    ([A_FAR], ["stop"], [A], ["stop"], 0.0),
    # right action, imperfect box: accuracy 1 x detection 2/3
    ([A_SHIFT], ["stop"], [A], ["stop"], 2 / 3),
]


@pytest.mark.parametrize(("pb", "pa", "gb", "ga", "score"), PREDICTION_CASES)
def test_prediction(pb, pa, gb, ga, score):
    assert prediction_score(pb, pa, gb, ga) == pytest.approx(score)


GT6 = [(0.0, 2.0 * k) for k in range(1, 7)]

PLANNING_CASES = [
    # perfect plan
    (GT6, 1.0),
    # 1 m constant lateral offset: 2 / (1 + e)
    ([(1.0, y) for _, y in GT6], 2 / (1 + math.e)),
    # L2 beyond L2_max is clipped: the same value as exactly L2_max
    ([(20.0, y) for _, y in GT6], 2 / (1 + math.exp(5.0))),
    # headings in the prediction are ignored (x, y only)
    ([(x, y, 0.3) for x, y in GT6], 1.0),
]


@pytest.mark.parametrize(("pred", "score"), PLANNING_CASES)
def test_planning(pred, score):
    assert planning_score(pred, GT6, l2_max=5.0) == pytest.approx(score)


def test_planning_waypoint_mismatch_raises():
    # the message names both counts (mutmut survivors: shape[1] instead of shape[0] in it)
    with pytest.raises(ValueError, match="planning: 5 predicted waypoints for 6 ground-truth ones"):
        planning_score(GT6[:5], GT6, l2_max=5.0)


def _random_boxes(rng, n):
    xy = rng.uniform(0, 400, (n, 2))
    wh = rng.uniform(5, 80, (n, 2))
    return [tuple(b) for b in np.concatenate([xy, xy + wh], 1)]


@pytest.mark.parametrize("seed", range(25))
def test_invariants(seed):
    # bounded in [0, 1]; perfect = 1; monotone in the error (box jitter, trajectory offset)
    rng = np.random.default_rng(seed)
    gt = _random_boxes(rng, int(rng.integers(1, 6)))
    actions = [str(a) for a in rng.choice(["stop", "left", "right", "straight"], len(gt))]
    assert perception_score(gt, gt) == 1.0
    assert prediction_score(gt, actions, gt, actions) == 1.0
    direction = rng.normal(size=(len(gt), 4))
    perc, pred = [], []
    for s in (0.0, 1.0, 3.0, 6.0, 12.0):
        jittered = [tuple(np.asarray(b) + s * d) for b, d in zip(gt, direction, strict=True)]
        perc.append(perception_score(jittered, gt))
        pred.append(prediction_score(jittered, actions, gt, actions))
    assert all(0.0 <= v <= 1.0 for v in perc + pred)
    assert all(a >= b - 1e-12 for a, b in pairwise(perc)), perc
    traj = np.cumsum(rng.normal([0, 2], [0.5, 1], (6, 2)), axis=0)
    offset = rng.normal(size=(6, 2))
    plan = [planning_score(traj + s * offset, traj, 5.0) for s in (0.0, 0.5, 1.0, 2.0, 4.0)]
    assert plan[0] == 1.0 and all(a > b for a, b in pairwise(plan)) and plan[-1] > 0


@pytest.mark.parametrize("seed", range(5))
def test_planning_loop_equals_vectorised(seed):
    # invariant: the batched planning score equals the per-trajectory one
    rng = np.random.default_rng(seed)
    gt = rng.normal(size=(32, 6, 2)) * 5
    pred = gt + rng.normal(size=(32, 6, 2)) * rng.uniform(0, 4, (32, 1, 1))
    batched = planning_scores(pred, gt, 5.0)
    assert np.allclose(batched, [planning_score(p, g, 5.0) for p, g in zip(pred, gt, strict=True)])
