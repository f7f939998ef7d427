"""Collision GT rasterisation: cells, layouts, class / seen filters, metric consistency."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autodrive_p3.boxes import box_corners
from autodrive_p3.metrics.occupancy import (
    keeps,
    rasterize,
    rasterize_frame,
)
from autodrive_p3.metrics.open_loop import evaluate


def box(step=1, x=0.0, y=10.0, yaw=math.pi / 2, length=4.0, width=2.0, category="vehicle.car", seen=True):
    return dict(step=step, x=x, y=y, yaw=yaw, length=length, width=width, category=category, seen=seen)


KEEP_CASES = [
    # car: in both conventions
    ("vehicle.car", True, "stp3", True),
    ("vehicle.car", True, "uniad", True),
    # an unseen car: UniAD has no visibility filter, ST-P3 keeps only seen instances
    ("vehicle.car", False, "uniad", True),
    ("vehicle.car", False, "stp3", False),
    # pedestrians: ST-P3 only
    ("human.pedestrian.adult", True, "stp3", True),
    ("human.pedestrian.adult", True, "uniad", False),
    # emergency vehicles: no detection class (UniAD), still a vehicle for ST-P3
    ("vehicle.emergency.ambulance", True, "uniad", False),
    ("vehicle.emergency.ambulance", True, "stp3", True),
    # both bus kinds and trailers are detection classes
    ("vehicle.bus.bendy", False, "uniad", True),
    ("vehicle.trailer", False, "uniad", True),
    # static objects: neither
    ("movable_object.barrier", True, "stp3", False),
    ("movable_object.trafficcone", True, "uniad", False),
    # animals are neither vehicle nor human
    ("animal", True, "stp3", False),
]


@pytest.mark.parametrize(("category", "seen", "convention", "kept"), KEEP_CASES)
def test_keeps(category, seen, convention, kept):
    assert keeps(category, seen, convention) is kept


def test_corners():
    # heading +y (yaw 90 deg): length along y, width along x
    c = box_corners(1.0, 10.0, math.pi / 2, 4.0, 2.0)
    assert np.allclose(sorted(map(tuple, c.round(9))), [(0, 8), (0, 12), (2, 8), (2, 12)])


def test_cells_uniad_and_stp3_mirror():
    # a box 10 m ahead, centred 3 m right: UniAD columns (x + 50) / 0.5, ST-P3 columns (50 - x) / 0.5
    b = box(x=3.0, y=10.0)
    u = rasterize_frame([b], "uniad")
    s = rasterize_frame([b], "stp3")
    rows, cols = np.nonzero(u)
    assert (rows.min(), rows.max(), cols.min(), cols.max()) == (116, 124, 104, 108)
    rows, cols = np.nonzero(s)
    assert (rows.min(), rows.max(), cols.min(), cols.max()) == (116, 124, 92, 96)
    assert np.array_equal(s[:, 1:], u[:, :0:-1])  # col_stp3 = 200 - col_uniad


def test_rotated_box_fills_a_rotated_area():
    # a 45 deg box covers about length x width / 0.25 cells, more than its corners' bounding box would allow
    g = rasterize_frame([box(yaw=math.pi / 4, length=8.0, width=2.0)], "uniad")
    assert 64 <= g.sum() <= 110
    assert g[120, 100]


def test_rasterize_steps_and_valid():
    # boxes go to their step's frame; valid is passed through; empty frames stay empty
    recs = [
        {"metric_ref": "a", "valid": [True] * 6, "boxes": [box(step=1), box(step=6, x=-5)]},
        {"metric_ref": "b", "valid": [True] * 4 + [False] * 2, "boxes": []},
    ]
    occ, valid = rasterize(recs, "uniad")
    assert occ.shape == (2, 6, 200, 200) and valid.tolist()[1] == [True] * 4 + [False] * 2
    assert occ.dtype == valid.dtype == rasterize_frame([box()], "uniad").dtype == bool
    assert occ[0, 0].any() and occ[0, 5].any() and not occ[0, 1:5].any() and not occ[1].any()


def test_rasterize_bad_records():
    # the errors name the record (its metric_ref) and what is wrong
    with pytest.raises(ValueError, match=r"^occupancy record 'a': box step 7 not in 1\.\.6$"):
        rasterize([{"metric_ref": "a", "valid": [True] * 6, "boxes": [box(step=7)]}], "uniad")
    with pytest.raises(ValueError, match=r"^occupancy record 'b': valid: expected 6, got 5$"):
        rasterize([{"metric_ref": "b", "valid": [True] * 5, "boxes": []}], "uniad")
    with pytest.raises(ValueError, match=r"^convention: expected one of \('stp3', 'uniad'\), got 'vad'$"):
        keeps("vehicle.car", True, "vad")


@pytest.mark.parametrize("convention", ["stp3", "uniad"])
def test_same_physical_collision_in_both_conventions(convention):
    # a car stopped 8 m ahead in our lane: driving through it collides, changing lane 4 m to the left does not
    recs = [{"metric_ref": "a", "valid": [True] * 6, "boxes": [box(step=t, x=0.0, y=8.0) for t in range(1, 7)]}]
    occ, valid = rasterize(recs, convention)
    gt = np.stack([np.full(6, -4.0), np.arange(1, 7) * 2.0], -1)[None]  # the GT changes lane to the left
    through = np.stack([np.zeros(6), np.arange(1, 7) * 2.0], -1)[None]
    r = evaluate(through, gt, occ, mask=valid, convention=convention)
    assert r["collision_per_step"].tolist() == [0, 1, 1, 1, 1, 0]  # 4..10 m ahead: through the car
    assert not evaluate(gt, gt, occ, mask=valid, convention=convention)["collision_per_step"].any()
