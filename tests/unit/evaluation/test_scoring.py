"""Evaluation scoring on a fixture with a scripted fake policy: hand-computed L2, collision, parse rate, PDMS."""

from __future__ import annotations

import dataclasses
import math

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from autodrive_p3.answer import target_text
from autodrive_p3.evaluation.baselines import BaselinePolicy, constant_velocity
from autodrive_p3.evaluation.scoring import (
    load_occupancy,
    navsim_metrics,
    nuscenes_metrics,
    score_answers,
    summary,
)
from autodrive_p3.policy.generate import Generation
from tests.factories import make_sample, straight_case, write_occupancy


def scripted(samples, texts):
    return [Generation(s.sample_id, t, 0.5, 10) for s, t in zip(samples, texts, strict=True)]


@pytest.fixture
def nuscenes(tmp_path):
    """Two samples driving 2 m per step straight ahead at 3 m/s (so constant velocity makes 1.5 m per step)."""
    future = [(0.0, 2.0 * k) for k in range(1, 7)]
    return [
        dataclasses.replace(
            make_sample(tmp_path, "nuscenes", i, "test"), future=future, speed=3.0, metric_ref=f"tok{i}"
        )
        for i in range(2)
    ]


def test_nuscenes_hand_computed(tmp_path, nuscenes):
    s0, s1 = nuscenes
    # Sample 0 answers the right boxes but plans 5 m to the right, onto a car moving along with that plan;
    # sample 1's answer is unparsable, so it is planned by constant velocity (error 0.5 m x step).
    shifted = dataclasses.replace(s0, future=[(5.0, y) for _, y in s0.future])
    texts = [target_text(shifted, "fast"), "I would keep the lane."]
    car = [
        {
            "step": k,
            "x": 5.0,
            "y": 2.0 * k,
            "yaw": math.pi / 2,
            "length": 4.0,
            "width": 2.0,
            "category": "vehicle.car",
            "seen": True,
        }
        for k in range(1, 7)
    ]
    occupancy = tmp_path / "occ.parquet"
    write_occupancy(
        occupancy,
        [
            {"metric_ref": "tok0", "valid": [True] * 6, "boxes": car},
            {"metric_ref": "tok1", "valid": [True] * 6, "boxes": []},
        ],
    )
    rows = score_answers(nuscenes, scripted(nuscenes, texts), perceives=True)
    assert [r["parsed"] for r in rows] == [True, False] and rows[1]["failure"] == "missing_tag"
    assert rows[1]["planning"] == constant_velocity(s1)
    assert [r["perception"] for r in rows] == [1.0, 0.0]
    s = summary(rows)
    assert s["unparsable_rate"] == 0.5 and s["perception"] == 0.5 and s["prediction"] == 0.5
    assert s["latency_mean_s"] == 0.5 and s["hz"] == 2.0
    m = nuscenes_metrics(rows, nuscenes, occupancy)
    # Per-step L2 averaged over the 2 samples: (5 + 0.5 k) / 2. ST-P3: mean of steps <= 2t; UniAD: step 2t.
    assert m["stp3/l2_1s"] == pytest.approx((2.75 + 3.0) / 2)
    assert m["stp3/l2_3s"] == pytest.approx(sum((5 + 0.5 * k) / 2 for k in range(1, 7)) / 6)
    assert m["uniad/l2_1s"] == pytest.approx(3.0) and m["uniad/l2_3s"] == pytest.approx(4.0)
    assert m["uniad/l2_avg"] == pytest.approx((3.0 + 3.5 + 4.0) / 3)
    # Sample 0 hits the car at every step, the GT (5 m to its left) never: 1 of 2 samples = 50 %.
    for conv in ("stp3", "uniad"):
        assert [m[f"{conv}/collision_{t}s"] for t in (1, 2, 3)] == pytest.approx([50.0, 50.0, 50.0])


def test_think_fraction_is_the_share_of_parsed_answers_that_reason(tmp_path):
    samples = [make_sample(tmp_path, "nuscenes", i, "test") for i in range(3)]
    # make_sample carries think texts: one detailed answer, one fast, one unparsable (enters neither side)
    texts = [target_text(samples[0], "detailed"), target_text(samples[1], "fast"), "I would keep the lane."]
    rows = score_answers(samples, scripted(samples, texts), perceives=True)
    assert [r["thinks"] for r in rows] == [True, False, None]
    assert summary(rows)["think_fraction"] == 0.5
    none_parsed = score_answers(samples[:1], scripted(samples[:1], ["no tags"]), perceives=True)
    assert "think_fraction" not in summary(none_parsed)


def test_gt_baseline_is_perfect_and_trajectory_baselines_skip_perception(tmp_path, nuscenes):
    occupancy = tmp_path / "occ.parquet"
    write_occupancy(occupancy, [{"metric_ref": s.metric_ref, "valid": [True] * 6, "boxes": []} for s in nuscenes])
    gt = BaselinePolicy("gt")
    rows = score_answers(nuscenes, gt.generate(nuscenes, "fast"), gt.perceives)
    assert summary(rows)["perception"] == 1.0 and summary(rows)["unparsable_rate"] == 0.0
    assert nuscenes_metrics(rows, nuscenes, occupancy)["stp3/l2_3s"] == 0.0
    cv = BaselinePolicy("constant_velocity")
    rows = score_answers(nuscenes, cv.generate(nuscenes, "fast"), cv.perceives)
    assert "perception" not in summary(rows) and summary(rows)["unparsable_rate"] == 0.0
    assert nuscenes_metrics(rows, nuscenes, occupancy)["uniad/l2_3s"] == pytest.approx(3.0)  # 0.5 m x step 6


def test_navsim_reference_plan_scores_one_and_fallback_is_constant_velocity(tmp_path):
    # Both samples drive straight at 5 m/s; the cases' reference keeps that speed.
    samples = [
        dataclasses.replace(
            make_sample(tmp_path, "navsim", i, "test"),
            ego_status=(5.0, 0.0, 0.0, 0.0),
            future=[(0.0, 2.5 * k) for k in range(1, 9)],
            future_heading=(0.0,) * 8,
            metric_ref=f"case{i}",
        )
        for i in range(2)
    ]
    cases = {s.metric_ref: straight_case(s.metric_ref, 5.0) for s in samples}
    texts = [target_text(samples[0], "fast"), "<answer_planning>[[0, 1]]</answer_planning>"]
    rows = score_answers(samples, scripted(samples, texts), perceives=True)
    assert [r["parsed"] for r in rows] == [True, False]
    m, per = navsim_metrics(rows, samples, cases)
    assert m["pdms_v1"] == 1.0 and m["epdms_v2"] == 1.0 and m["epdms_v2_hpf"] == 1.0
    assert per == [{"pdms_v1": 1.0, "epdms_v2": 1.0, "epdms_v2_hpf": 1.0}] * 2  # CV = the reference here
    for key in ("nc", "dac", "ddc", "ep", "ttc", "comfort"):
        assert m[f"pdms_v1/{key}"] == 1.0
    for key in ("nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc"):
        assert m[f"epdms_v2/{key}"] == 1.0
    with pytest.raises(KeyError, match="case0"):
        navsim_metrics(rows, samples, {})


def test_occupancy_parquet_contract(tmp_path):
    # the occupancy.parquet schema of HELPERS.md reads back in the requested order
    path = tmp_path / "occupancy.parquet"
    rows = [
        {
            "metric_ref": "t1",
            "valid": [True] * 6,
            "boxes": [
                dict(step=2, x=0.0, y=10.0, yaw=math.pi / 2, length=4.0, width=2.0, category="vehicle.car", seen=True)
            ],
        },
        {"metric_ref": "t2", "valid": [True] * 6, "boxes": []},
    ]
    write_occupancy(path, rows)
    occ, valid = load_occupancy(path, ["t2", "t1"], "stp3")
    assert not occ[0].any() and occ[1, 1].any() and valid.all()
    with pytest.raises(KeyError, match="t3"):
        load_occupancy(path, ["t3"], "stp3")
    pq.write_table(pa.table({"metric_ref": ["x"]}), tmp_path / "bad.parquet")  # not written by write_occupancy
    with pytest.raises(ValueError, match="bad.parquet: schema '\\(none\\)'"):
        load_occupancy(tmp_path / "bad.parquet", ["x"], "stp3")
