"""NAVSIM PDM scorer, its entry points: the per-case geometry cache, the defaults of score_batch / score_many /
score_dataset, which frames pair for extended comfort and with which overlap, and aggregate's edge cases
(docs/metrics.md §2.5-2.7; docs/mutation.md, metrics/pdms.py)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from autodrive_p3.metrics import navsim_sim as sim
from autodrive_p3.metrics import pdms
from autodrive_p3.metrics.navsim_comfort import extended_comfort
from tests.unit.metrics.pdms_scenes import base_case, straight

ONES = dict.fromkeys(pdms.KEYS["v2"], 1.0)


def test_geometry_is_cached_per_case_object():
    case = base_case(token="cached")
    geom = pdms.geometry(case)
    assert pdms.geometry(case) is geom  # built once, reused for every later trajectory of the case
    assert pdms.geometry(copy.deepcopy(case)) is not geom  # keyed by the case object, not by its content


def test_geometry_cache_keeps_the_most_recently_used():
    cases = [base_case(token=f"lru{i}") for i in range(pdms._CACHE_SIZE + 1)]
    geoms = [pdms.geometry(c) for c in cases[:-1]]
    assert pdms.geometry(cases[0]) is geoms[0]  # a full cache holds _CACHE_SIZE cases; cases[0] is now the newest
    newest = pdms.geometry(cases[-1])  # one more than the cache holds: the least recently used (cases[1]) goes
    assert pdms.geometry(cases[-1]) is newest
    assert pdms.geometry(cases[0]) is geoms[0]
    assert pdms.geometry(cases[1]) is not geoms[1]


def test_score_batch_defaults_to_no_human_filter():
    rows, states = pdms.score_batch(base_case(), np.array([straight(10)]), "v1")  # v1 has no filter: no error
    assert rows == [dict.fromkeys(pdms.KEYS["v1"], 1.0)] and states.shape == (1, 41, 11)
    off_road = base_case(human_trajectory=straight(10, dy=-6))  # the human drove off-road too
    assert pdms.score_batch(off_road, np.array([straight(10, dy=-6)]), "v2")[0][0]["dac"] == 0.0


def test_human_filter_message():
    with pytest.raises(ValueError) as err:
        pdms.score(base_case(), straight(10), "v1", human_penalty_filter=True)
    assert str(err.value) == "human_penalty_filter exists in navsim v2 only (use version='v2')"


def test_score_many_defaults_to_v1():
    assert pdms.score_many(base_case(), [straight(10)]) == [dict.fromkeys(pdms.KEYS["v1"], 1.0)]


def test_score_dataset_human_filter():
    case = base_case(token="off", human_trajectory=straight(10, dy=-6))
    poses = {"off": straight(10, dy=-6)}
    assert pdms.score_dataset([case], poses)[0]["dac"] == 0.0  # off by default
    row = pdms.score_dataset([case], poses, human_penalty_filter=True)[0]
    assert row["dac"] == 1.0 and row["ddc"] == 1.0 and row["lk"] == 1.0  # the human's zeros are filtered


def test_previous_frames_need_a_log_a_timestamp_and_an_original_scene():
    frames = [
        base_case(token="a", log_name="log", timestamp=0.0),
        base_case(token="b", log_name="log", timestamp=0.5),
        base_case(token="c", log_name="log", timestamp=1.0, scene_type="SYNTHETIC"),  # never paired
        base_case(token="d", timestamp=1.5),  # no log_name
        base_case(token="e", log_name="log"),  # no timestamp
        base_case(token="f"),
    ]
    assert pdms.previous_frames(frames) == {"b": ("a", 0.5)}


def test_extended_comfort_overlap_follows_the_frame_gap():
    # a heading zigzag of period 2 steps: frames 0.4 s apart overlap by 4 steps and then agree exactly; an overlap
    # of 5 steps (0.5 s) puts them in opposite phase
    zigzag = np.zeros((41, 11))
    zigzag[:, sim.H] = 0.05 * (-1.0) ** np.arange(41)
    assert extended_comfort(zigzag, zigzag, 0.4) == 1.0 and extended_comfort(zigzag, zigzag, 0.5) == 0.0
    rows = [{"token": "a", **ONES}, {"token": "b", **ONES}]
    pdms.add_extended_comfort(rows, {"a": zigzag, "b": zigzag.copy()}, {"b": ("a", 0.4)})
    assert math.isnan(rows[0]["ec"]) and rows[0]["score"] == 1.0
    assert rows[1]["ec"] == 1.0 and rows[1]["score"] == 1.0


def test_aggregate_edge_cases():
    assert pdms.aggregate([]) == {"n": 0.0, "n_rejected": 0.0}
    one = pdms.aggregate([{"token": "a", **ONES, "ec": math.nan}])
    assert math.isnan(one.pop("ec")) and one == {**ONES, "n": 1.0, "n_rejected": 0.0}
    case = base_case()
    bad = np.array(case["pdm_reference"])
    bad[4, 0] = math.nan
    good, rejected = pdms.score_many(case, [case["pdm_reference"], bad], "v2")
    agg = pdms.aggregate([{"token": "r", **rejected}, {"token": "g", **good}, {"token": "h", **good}])
    assert agg["n"] == 3.0 and agg["n_rejected"] == 1.0  # a rejected row first: its reason is no column
    assert agg["score"] == pytest.approx(2 * good["score"] / 3) and "rejected" not in agg
