"""nuScenes open-loop L2 / collision: hand-built cases per convention, the ego footprint, loop == vectorised."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from autodrive_p3.metrics.open_loop import (
    GRID,
    box_collision,
    ego_footprint,
    evaluate,
    evaluate_loop,
    horizon_values,
    l2_per_step,
    polygon_pixels,
    trajectory_problem,
)

STEPS = np.arange(1, 7)


def straight(speed=4.0, n=1):
    """GT driving straight ahead at ``speed`` m/s: (n, 6, 2), 0.5 s steps."""
    return np.repeat(np.stack([np.zeros(6), STEPS * 0.5 * speed], -1)[None], n, axis=0)


def empty(n=1):
    return np.zeros((n, 6, GRID, GRID), bool)


def test_footprint_is_the_reference_box():
    # ego box 4.084 x 1.85 m, centre 0.5 m ahead: rows 97..104 (forward), cols 98..101 (lateral), 32 cells
    rr, cc = ego_footprint()
    assert sorted(set(rr.tolist())) == list(range(97, 105))
    assert sorted(set(cc.tolist())) == list(range(98, 102))
    assert len(rr) == 32


def _one_cell(row: int, col: int) -> np.ndarray:
    occ = empty()
    occ[0, :, row, col] = True
    return occ


# Collision box margins: the ego parked at the waypoint (0, 0) covers rows 97..104 x cols 98..101 (UniAD layout);
# one occupied cell just outside, on and just inside each edge of the box.
BOX_MARGINS = [
    (96, 100, False),  # rear: one row behind the box
    (97, 100, True),  # rear row of the box
    (98, 100, True),  # one row inside
    (103, 100, True),  # one row inside the front
    (104, 100, True),  # front row
    (105, 100, False),  # one row ahead of the box
    (100, 97, False),  # one column left of the box
    (100, 98, True),  # left column
    (100, 99, True),  # one column inside
    (100, 100, True),  # one column inside the right edge
    (100, 101, True),  # right column
    (100, 102, False),  # one column right of the box
]


@pytest.mark.parametrize(("row", "col", "hit"), BOX_MARGINS)
def test_collision_box_margins(row, col, hit):
    assert bool(box_collision(np.zeros((1, 6, 2)), _one_cell(row, col), "uniad").all()) is hit


# Cell index = int(m / 0.5 + offset), truncated: the front row 104 reaches row 105 once the waypoint is 0.5 m ahead.
FORWARD_SHIFT = [
    (0.49, False),  # 0.98 cells: truncated to 0, the front row is still 104
    (0.5, True),  # exactly one cell: the front row is 105
    (0.51, True),  # just over one cell
]


@pytest.mark.parametrize(("y", "hit"), FORWARD_SHIFT)
def test_collision_cell_truncation_boundary(y, hit):
    pred = np.zeros((1, 6, 2)) + [0.0, y]
    assert bool(box_collision(pred, _one_cell(105, 100), "uniad").all()) is hit


def test_polygon_pixels_matches_skimage_documented_example():
    # skimage.draw.polygon(r=[1, 2, 8], c=[1, 7, 4]) as printed in scikit-image's docstring (vertices included)
    rr, cc = polygon_pixels(np.array([1, 2, 8]), np.array([1, 7, 4]))
    img = np.zeros((10, 10), int)
    img[rr, cc] = 1
    expected = [
        "0000000000",
        "0100000000",
        "0011111100",
        "0011111000",
        "0001111000",
        "0001110000",
        "0000110000",
        "0000100000",
        "0000100000",
        "0000000000",
    ]
    assert ["".join(map(str, row)) for row in img] == expected


POLYGON_CASES = [
    # axis-aligned rectangle with integer corners: the closed rectangle, edges included
    ([1, 1, 3, 3], [1, 4, 4, 1], {(r, c) for r in range(1, 4) for c in range(1, 5)}),
    # rectangle with fractional corners: only the integer points strictly inside
    ([0.5, 0.5, 2.5, 2.5], [0.5, 1.5, 1.5, 0.5], {(1, 1), (2, 1)}),
    # negative coordinates are cut at 0 (skimage starts the scan at max(0, min))
    ([-2, -2, 1, 1], [0, 1, 1, 0], {(0, 0), (0, 1), (1, 0), (1, 1)}),
    # a vertex exactly 1e-12 right of pixel (1, 0), then exactly 1e-12 below pixel (0, 1): the vertex tolerance is
    # strict, so neither pixel is in
    ([1, 0, 2], [1e-12, 2, 2], {(0, 2), (1, 1), (1, 2), (2, 2)}),
    ([1e-12, 2, 2], [1, 0, 2], {(1, 1), (2, 0), (2, 1), (2, 2)}),
]


@pytest.mark.parametrize(("rows", "cols", "cells"), POLYGON_CASES)
def test_polygon_pixels_cases(rows, cols, cells):
    rr, cc = polygon_pixels(np.array(rows, float), np.array(cols, float))
    assert set(zip(rr.tolist(), cc.tolist(), strict=True)) == cells


def _grid_with(cells, n=1, steps=range(6)):
    occ = empty(n)
    for r, c in cells:
        occ[:, list(steps), r, c] = True
    return occ


# An obstacle 3 m to the RIGHT, 4-4.5 m ahead: row (4 + 50) / 0.5 = 108, column 106 (uniad: cols = right),
# 94 (stp3: cols = left).
RIGHT_UNIAD = [(108, 106)]
RIGHT_STP3 = [(108, 94)]

COLLISION_CASES = [
    # swerving 3 m right into the obstacle collides in the UniAD layout ...
    ("uniad", RIGHT_UNIAD, [3.0, 0.0], True),
    # ... and in the ST-P3 layout with the obstacle drawn on the left-indexed columns
    ("stp3", RIGHT_STP3, [3.0, 0.0], True),
    # swerving left misses it in both
    ("uniad", RIGHT_UNIAD, [-3.0, 0.0], False),
    ("stp3", RIGHT_STP3, [-3.0, 0.0], False),
    # the same physical obstacle in the wrong layout is on the other side: a left swerve "hits" it
    ("stp3", RIGHT_UNIAD, [-3.0, 0.0], True),
]


@pytest.mark.parametrize(("convention", "cells", "offset", "hit"), COLLISION_CASES)
def test_collision_layouts(convention, cells, offset, hit):
    pred = np.zeros((1, 6, 2)) + [offset[0], 4.0]  # parked 4 m ahead, shifted sideways
    col = box_collision(pred, _grid_with(cells), convention)
    assert bool(col.all()) is hit


def test_l2_horizons_per_convention():
    # error growing 0.1 m per step: ST-P3 averages steps <= 2t, UniAD takes step 2t
    gt = straight()
    pred = gt + np.stack([STEPS * 0.1, np.zeros(6)], -1)
    stp3 = evaluate(pred, gt, empty(), convention="stp3")
    uniad = evaluate(pred, gt, empty(), convention="uniad")
    assert [stp3[f"l2_{t}s"] for t in (1, 2, 3)] == pytest.approx([0.15, 0.25, 0.35])
    assert [uniad[f"l2_{t}s"] for t in (1, 2, 3)] == pytest.approx([0.2, 0.4, 0.6])
    assert uniad["l2_per_step"] == pytest.approx(STEPS * 0.1)


def test_collision_horizons_per_convention():
    # a collision at the last step only: 1/6 averaged over 3 s (ST-P3), 1.0 at 3 s (UniAD)
    gt = straight(speed=2.0)
    pred = gt.copy()
    pred[0, 5] = [3.0, 4.0]  # the last waypoint swerves into the obstacle 3 m right, 4 m ahead
    for conv, cells in (("stp3", RIGHT_STP3), ("uniad", RIGHT_UNIAD)):
        r = evaluate(pred, gt, _grid_with(cells), convention=conv)
        expected = {"stp3": [0.0, 0.0, 1 / 6], "uniad": [0.0, 0.0, 1.0]}[conv]
        assert [r[f"collision_{t}s"] for t in (1, 2, 3)] == pytest.approx(expected)


def test_gt_collision_is_excluded_but_counted_in_the_denominator():
    # sample 0: GT itself collides (excluded); sample 1: pred collides, GT does not -> 1 / 2 samples
    gt = np.zeros((2, 6, 2)) + [3.0, 4.0]
    gt[1] = [-3.0, 4.0]
    pred = np.zeros((2, 6, 2)) + [3.0, 4.0]
    r = evaluate(pred, gt, _grid_with(RIGHT_UNIAD, n=2), convention="uniad")
    assert r["collision_per_step"] == pytest.approx([0.5] * 6)
    assert r["gt_collision_per_step"] == pytest.approx([0.5] * 6)


def test_mask_zeroes_l2_and_excludes_collision():
    # UniAD masking: an invalid step adds 0 to L2 and never collides; N stays the denominator
    gt = straight(n=2)
    pred = np.zeros((2, 6, 2)) + [3.0, 4.0]  # parked on the obstacle
    mask = np.ones((2, 6), bool)
    mask[1, 3:] = False
    r = evaluate(pred, gt, _grid_with(RIGHT_UNIAD, n=2), mask=mask, convention="uniad")
    assert r["collision_per_step"] == pytest.approx([1, 1, 1, 0.5, 0.5, 0.5])
    full = evaluate(pred, gt, _grid_with(RIGHT_UNIAD, n=2), convention="uniad")
    assert r["l2_per_step"][3:] == pytest.approx(full["l2_per_step"][3:] / 2)


def test_off_grid_box_is_tested_on_the_border():
    # clipping: a waypoint 80 m ahead tests the last row of the grid
    occ = empty()
    occ[0, :, GRID - 1, 98:102] = True
    pred = np.zeros((1, 6, 2)) + [0.0, 80.0]
    assert box_collision(pred, occ, "uniad").all()
    assert not box_collision(np.zeros((1, 6, 2)), occ, "uniad").any()


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="pred and gt"):
        evaluate(np.zeros((1, 5, 2)), np.zeros((1, 5, 2)), empty())
    with pytest.raises(ValueError, match="occupancy"):
        evaluate(np.zeros((2, 6, 2)), np.zeros((2, 6, 2)), empty())
    with pytest.raises(ValueError, match="convention"):
        evaluate(np.zeros((1, 6, 2)), np.zeros((1, 6, 2)), empty(), convention="vad")


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("convention", ["stp3", "uniad"])
def test_loop_equals_vectorised(seed, convention):
    # invariant: the per-sample loop (the reference classes' structure) equals the vectorised metric
    rng = np.random.default_rng(seed)
    n = 12
    gt = np.cumsum(rng.normal([0, 2], [0.3, 1.0], (n, 6, 2)), axis=1)
    pred = gt + rng.normal(0, 1.5, (n, 6, 2))
    pred[0] = rng.uniform(-60, 60, (6, 2))  # partly off the grid
    occ = rng.random((n, 6, GRID, GRID)) < 0.02
    mask = rng.random((n, 6)) > 0.1
    a = evaluate(pred, gt, occ, mask=mask, convention=convention)
    b = evaluate_loop(pred, gt, occ, mask=mask, convention=convention)
    for key, value in b.items():
        assert np.allclose(a[key], value), key


@pytest.mark.parametrize("seed", range(4))
def test_invariants(seed):
    # perfect prediction: L2 0 and no collision; L2 grows with the error; collision rate within [0, 1]
    rng = np.random.default_rng(seed)
    gt = np.cumsum(rng.normal([0, 2], [0.3, 1.0], (8, 6, 2)), axis=1)
    occ = rng.random((8, 6, GRID, GRID)) < 0.05
    noise = rng.normal(0, 1, (8, 6, 2))
    perfect = evaluate(gt, gt, occ)
    assert perfect["l2_3s"] == 0.0 and perfect["collision_3s"] == 0.0
    l2 = [evaluate(gt + s * noise, gt, occ)["l2_3s"] for s in (0.5, 1.0, 2.0)]
    assert l2[0] < l2[1] < l2[2]
    r = evaluate(gt + 3 * noise, gt, occ, convention="uniad")
    assert all(0.0 <= r[f"collision_{t}s"] <= 1.0 for t in (1, 2, 3))


@pytest.mark.parametrize("value", [np.nan, np.inf, 1e20])  # NaN / Inf were averaged in silently
def test_non_finite_or_absurd_predictions_are_rejected_with_a_reason(value):
    pred, gt = straight(n=2), straight(n=2)
    pred[1, 3, 0] = value
    out = evaluate(pred, gt, empty(2))
    assert out["n_rejected"] == 1 and 1 in out["rejected"] and out["n_samples"] == 1
    assert out["l2_3s"] == 0.0  # the valid sample alone


def test_polygon_pixels_order_and_no_warning():
    # row-major order, as skimage.draw.polygon; the horizontal edges divide by zero without a warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rr, cc = polygon_pixels(np.array([1.0, 1.0, 3.0, 3.0]), np.array([1.0, 2.5, 2.5, 1.0]))
    assert list(zip(rr.tolist(), cc.tolist(), strict=True)) == [(1, 1), (1, 2), (2, 1), (2, 2), (3, 1), (3, 2)]


def test_huge_coordinates_are_tested_on_the_border():
    # the float is clipped before the int32 cast: 1e12 m ahead is the last row (an int32 overflow would wrap to
    # row 0), 1e12 m behind the first
    occ = empty()
    occ[0, :, GRID - 1, 98:102] = True
    assert box_collision(np.zeros((1, 6, 2)) + [0.0, 1e12], occ, "uniad").all()
    occ = empty()
    occ[0, :, 0, 98:102] = True
    assert box_collision(np.zeros((1, 6, 2)) + [0.0, -1e12], occ, "uniad").all()


def test_loop_equals_vectorised_without_mask_and_on_the_border():
    # the defaults (no mask, ST-P3) and the border rows / columns, where both clip the cell index to 0..199
    rng = np.random.default_rng(7)
    gt = np.cumsum(rng.normal([0, 2], [0.3, 1.0], (4, 6, 2)), axis=1)
    pred = gt + rng.normal(0, 1.5, (4, 6, 2))
    pred[0, :, 1], pred[1, :, 0] = 80.0, -80.0  # 80 m ahead: row 199; 80 m right: ST-P3 col 199
    occ = empty(4)
    occ[:, :, GRID - 1, :] = occ[:, :, :, GRID - 1] = True  # only the last row and column are occupied
    a, b = evaluate(pred, gt, occ), evaluate_loop(pred, gt, occ)
    assert a["collision_per_step"].tolist() == [0.5] * 6  # samples 0 and 1, on the border at every step
    for key, value in b.items():
        assert np.allclose(a[key], value), key


def test_l2_per_step_uses_x_and_y_only():
    # rows may carry more columns (a heading): only the first two count
    gt = np.zeros((6, 3))
    pred = np.tile([3.0, 4.0, 1.0], (6, 1))
    assert l2_per_step(pred, gt).tolist() == [5.0] * 6


def test_trajectory_problem_reasons_and_bound():
    # the bound is strict: 1e4 m is still a plan; the reasons are part of the evaluation report
    assert trajectory_problem(np.full((6, 2), 1e4)) is None
    assert trajectory_problem(np.full((6, 2), -1.0001e4)) == "|coordinate| above 10000 m"
    assert trajectory_problem(np.array([[np.inf, 0.0]] * 6)) == "non-finite coordinate"
    assert trajectory_problem(np.zeros((0, 2))) is None


def test_nothing_rejected_is_reported():
    out = evaluate(straight(), straight(), empty())
    assert (out["n_rejected"], out["rejected"], out["n_samples"]) == (0, {}, 1)


def test_rejection_keeps_the_mask_and_the_convention():
    # sample 1 is rejected; sample 0 keeps its mask (step 4 invalid: no L2, no collision) and UniAD's horizons
    gt = straight(n=2)
    pred = np.zeros((2, 6, 2)) + [3.0, 4.0]  # parked on the obstacle
    pred[1, 0, 0] = np.nan
    mask = np.ones((2, 6), bool)
    mask[0, 3] = False
    occ = _grid_with(RIGHT_UNIAD, n=2)
    out = evaluate(pred, gt, occ, mask=mask, convention="uniad")
    alone = evaluate(pred[:1], gt[:1], occ[:1], mask=mask[:1], convention="uniad")
    assert out["n_rejected"] == 1 and out["rejected"] == {1: "non-finite coordinate"}
    assert out["l2_per_step"][3] == 0.0 and out["collision_per_step"].tolist() == [1, 1, 1, 0, 1, 1]
    for key in ("l2_1s", "l2_2s", "l2_3s", "collision_1s", "collision_2s", "collision_3s"):
        assert out[key] == alone[key], key
    assert out["collision_2s"] == 0.0  # UniAD: the value at step 4 (ST-P3 would average steps 1..4: 0.75)


def test_error_messages():
    gt = straight()
    with pytest.raises(ValueError, match=r"^mask: expected \(1, 6\), got \(1, 5\)$"):
        evaluate(gt, gt, empty(), mask=np.ones((1, 5), bool))
    with pytest.raises(ValueError, match="^no samples to evaluate$"):
        evaluate(np.zeros((0, 6, 2)), np.zeros((0, 6, 2)), empty(0))
    with pytest.raises(
        ValueError, match=r"^no valid prediction to evaluate: all 1 rejected \(non-finite coordinate\)"
    ):
        evaluate(gt + np.nan, gt, empty())
    with pytest.raises(ValueError, match=r"^convention: expected one of \('stp3', 'uniad'\), got 'vad'$"):
        horizon_values(np.zeros(6), "vad")
