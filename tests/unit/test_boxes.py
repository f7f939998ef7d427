"""Box geometry: the oriented footprint (corner order, rotation, broadcasting, callers' orders), IoU boundary,
IoU of degenerate and sub-pixel boxes, matching with an empty side, float64 whatever the input dtype."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autodrive_p3.boxes import box_corners, iou_matrix, match
from autodrive_p3.metrics.navsim_geometry import box_corners as navsim_corners
from autodrive_p3.world.camera import box_corners as camera_corners


def test_order_and_rotation():
    # heading +y (yaw 90 deg): the front is at +y, the left side at -x
    c = box_corners(1.0, 2.0, math.pi / 2, 4.0, 2.0)
    assert np.allclose(c, [[0.0, 4.0], [2.0, 4.0], [2.0, 0.0], [0.0, 0.0]])


def test_broadcasts_and_keeps_size():
    rng = np.random.default_rng(0)
    x, y, yaw = rng.uniform(-5, 5, (3, 7, 3))
    c = box_corners(x, y, yaw, 4.0, 2.0)
    assert c.shape == (7, 3, 4, 2)
    assert np.allclose(np.linalg.norm(c[..., 0, :] - c[..., 1, :], axis=-1), 2.0)  # front edge = width
    assert np.allclose(np.linalg.norm(c[..., 1, :] - c[..., 2, :], axis=-1), 4.0)  # side edge = length
    assert np.allclose(c.mean(axis=-2), np.stack([x, y], -1))


def test_callers_reorder_the_same_corners():
    fp = box_corners(3.0, -1.0, 0.3, 4.5, 1.9)
    assert np.array_equal(navsim_corners(3.0, -1.0, 0.3, 4.5, 1.9), fp[[0, 3, 2, 1]])  # FL, RL, RR, FR
    cam = camera_corners(3.0, -1.0, 0.8, 0.3, 4.5, 1.9, 1.6)
    assert np.array_equal(cam[:4, :2], fp) and np.array_equal(cam[4:, :2], fp)  # bottom four, then top four
    assert cam[:4, 2].tolist() == [0.0] * 4 and np.allclose(cam[4:, 2], 1.6)


# True-positive boundary of the matching (IoU >= 0.5, the authors' release): A = 10 x 10, the predicted box keeps
# A's width and the height h, so IoU = h / 10 exactly (a float with an exact binary half at h = 5).
A = (0.0, 0.0, 10.0, 10.0)
IOU_BOUNDARY = [
    ((0.0, 0.0, 10.0, 4.99), 0),  # IoU 0.499: just below, no true positive
    ((0.0, 0.0, 10.0, 5.0), 1),  # IoU 0.5 exactly: a true positive (>=, not >)
    ((0.0, 0.0, 10.0, 5.01), 1),  # IoU 0.501: just above
]


@pytest.mark.parametrize(("pred", "n_tp"), IOU_BOUNDARY)
def test_match_iou_threshold_boundary(pred, n_tp):
    rows, cols, ious = match([pred], [A])
    assert len(ious) == n_tp
    if n_tp:
        assert ious[0] == pytest.approx(pred[3] / 10.0)


def test_3d_corners_follow_the_devkit_and_agree_between_yaw_and_matrix():
    # The nuScenes devkit's Box.corners() order (front face first), from a yaw or from the devkit's rotation matrix.
    from nuscenes.utils.data_classes import Box
    from pyquaternion import Quaternion

    from autodrive_p3.boxes import box_corners_3d

    rng = np.random.default_rng(3)
    for _ in range(50):
        centre, (ln, w, h), yaw = rng.normal(size=3) * 20, rng.uniform(0.5, 6, size=3), rng.uniform(-np.pi, np.pi)
        q = Quaternion(axis=[0, 0, 1], angle=yaw)
        devkit = Box(centre, [w, ln, h], q).corners()
        assert np.allclose(box_corners_3d(centre, (ln, w, h), yaw), devkit, atol=1e-9)
        assert np.allclose(box_corners_3d(centre, (ln, w, h), q.rotation_matrix), devkit, atol=1e-9)


def test_float64_whatever_the_input_dtype():
    # float32 inputs are widened first, so the results are bit for bit those of the same values in float64
    b32 = np.array([[0.1, 0.2, 0.7, 0.9], [0.3, 0.1, 1.3, 0.6]], np.float32)
    b64 = b32.astype(np.float64)
    for pred, gt in ((b32, b64), (b64, b32), (b32, b32)):
        iou = iou_matrix(pred, gt)
        assert iou.dtype == np.float64 and np.array_equal(iou, iou_matrix(b64, b64))
    args32 = [np.float32(v) for v in (1.1, -2.3, 0.7, 4.3, 1.9)]
    c = box_corners(*args32)
    assert c.dtype == np.float64 and np.array_equal(c, box_corners(*map(np.float64, args32)))


IOU_CASES = [
    ((0.0, 0.0, 0.5, 0.5), (0.0, 0.0, 0.5, 0.25), 0.5),  # sub-pixel boxes (union 0.25 px^2): no area clipped at 1
    ((0.0, 0.0, 2.0, 0.5), (1.0, 0.0, 3.0, 0.5), 1 / 3),  # union 1.5 px^2
    ((1.0, 1.0, 1.0, 3.0), (0.0, 0.0, 2.0, 2.0), 0.0),  # zero-width prediction
    ((1.0, 1.0, 1.0, 3.0), (2.0, 2.0, 2.0, 2.0), 0.0),  # both degenerate: union 0 -> 0, not nan
]


@pytest.mark.parametrize(("pred", "gt", "iou"), IOU_CASES)
def test_iou_cases(pred, gt, iou):
    assert iou_matrix([pred], [gt])[0, 0] == pytest.approx(iou, abs=1e-12)


def test_iou_of_many_degenerate_boxes_is_zero():
    # 64 x 64 pairs of zero-width boxes: every union is 0, so every cell must be the 0 the output starts from
    # (a division without it leaves those cells uninitialised)
    d = [(5.0 + i, 3.0, 5.0 + i, 7.0) for i in range(64)]
    assert not np.any(iou_matrix(d, d))


@pytest.mark.parametrize(("pred", "gt"), [([], [A]), ([A], []), ([], [])])
def test_match_with_an_empty_side(pred, gt):
    rows, cols, ious = match(pred, gt)
    assert rows.shape == cols.shape == ious.shape == (0,)
    assert rows.dtype == cols.dtype == np.intp and ious.dtype == np.float64
    assert np.zeros((3, 3))[rows, cols].shape == (0,)  # usable as indices
