"""The reported nuScenes figures: the keys of each convention, L2 in metres and collision in percent per horizon,
and their averages over the three horizons."""

from __future__ import annotations

import numpy as np
import pytest

from autodrive_p3.metrics.nuscenes import open_loop_metrics

GT = np.stack([np.zeros(6), np.arange(1, 7) * 2.0], -1)[None]  # 2 m per step straight ahead


def case(convention):
    # the error grows 1 m per step (x right), and the prediction hits a box at steps 4 and 6 only
    pred = GT + np.stack([np.arange(1, 7, dtype=float), np.zeros(6)], -1)[None]
    occ = np.zeros((1, 6, 200, 200), bool)
    col = 100 + np.array([4, 6]) * (-2 if convention == "stp3" else 2)  # x = 4 m and 6 m in the layout
    rows = 100 + np.array([8, 12]) * 2  # y = 8 m and 12 m
    occ[0, [3, 5], rows, col] = True
    return open_loop_metrics(pred, GT, occ, np.ones((1, 6), bool), convention)


EXPECTED = {
    # stp3: the mean of the per-step values of steps 1..2t; uniad: the value at step 2t
    "stp3": {"l2": [1.5, 2.5, 3.5], "collision": [0.0, 25.0, 100 / 3]},
    "uniad": {"l2": [2.0, 4.0, 6.0], "collision": [0.0, 100.0, 100.0]},
}


@pytest.mark.parametrize("convention", ["stp3", "uniad"])
def test_keys_values_and_averages(convention):
    m = case(convention)
    assert list(m) == [f"{convention}/{k}_{t}" for k in ("l2", "collision") for t in ("1s", "2s", "3s", "avg")]
    assert all(type(v) is float for v in m.values())
    for kind, values in EXPECTED[convention].items():
        assert [m[f"{convention}/{kind}_{t}s"] for t in (1, 2, 3)] == pytest.approx(values, abs=1e-12)
        assert m[f"{convention}/{kind}_avg"] == pytest.approx(np.mean(values), abs=1e-12)


def test_invalid_steps_add_nothing_but_the_sample_counts():
    # an invalid step: no L2 and no collision, and the denominator stays N (two samples, one of them perfect)
    pred = np.concatenate([GT + [3.0, 0.0], GT])
    valid = np.ones((2, 6), bool)
    valid[0, 1] = False
    m = open_loop_metrics(pred, np.concatenate([GT, GT]), np.zeros((2, 6, 200, 200), bool), valid, "uniad")
    assert (m["uniad/l2_1s"], m["uniad/l2_2s"]) == (0.0, 1.5)
