"""TRL reward callables: signature, columns, conversational completions, format gate, registry, PDMS plug-in."""

from __future__ import annotations

import json
import math
import pickle
from itertools import pairwise

import numpy as np
import pytest
from trl.trainer.utils import get_callable_name

from autodrive_p3.answer import TAGS
from autodrive_p3.config import RewardsConfig, RewardWeightsConfig
from autodrive_p3.rewards import (
    REWARDS,
    FormatReward,
    PdmsReward,
    PerceptionReward,
    PlanningReward,
    PredictionReward,
    TotalReward,
    answer_to_navsim_poses,
    build_rewards,
    load_metric_cases,
)

from .scorers import lateral_scorer

KEY_OBJECTS = [
    {"label": "car", "bbox_2d": [10.0, 20.0, 60.0, 80.0], "action": "stop", "distance": 12.0},
    {"label": "pedestrian", "bbox_2d": [200.0, 50.0, 220.0, 120.0], "action": "left", "distance": 8.0},
]
FUTURE = [[0.0, 2.0 * k] for k in range(1, 7)]


def answer(perception=None, prediction=None, planning=None, think=("", "", "")) -> str:
    perception = (
        [{"bbox_2d": o["bbox_2d"], "label": o["label"]} for o in KEY_OBJECTS] if perception is None else perception
    )
    prediction = (
        [{"bbox_2d": o["bbox_2d"], "action": o["action"]} for o in KEY_OBJECTS] if prediction is None else prediction
    )
    planning = FUTURE if planning is None else planning
    values = (think[0], json.dumps(perception), think[1], json.dumps(prediction), think[2], json.dumps(planning))
    return "\n".join(f"<{t}>{v}</{t}>" for t, v in zip(TAGS, values, strict=True))


def columns(n: int, **extra) -> dict:
    return {"key_objects": [KEY_OBJECTS] * n, "future": [FUTURE] * n, **{k: [v] * n for k, v in extra.items()}}


PERFECT = answer()
NAMES = ("format", "perception", "prediction", "planning")

REWARD_CASES = [
    # perfect fast-mode answer: every component 1
    (PERFECT, (1.0, 1.0, 1.0, 1.0)),
    # perfect detailed answer: same
    (answer(think=("two objects", "the car stops", "keep lane")), (1.0, 1.0, 1.0, 1.0)),
    # prose: all 0
    ("Keep straight and slow down.", (0.0, 0.0, 0.0, 0.0)),
    # missing one object in perception: P = 1, R = 1/2
    (answer(perception=[{"bbox_2d": KEY_OBJECTS[0]["bbox_2d"], "label": "car"}]), (1.0, 0.75, 1.0, 1.0)),
    # wrong actions: prediction 0, the rest unaffected
    (answer(prediction=[{"bbox_2d": o["bbox_2d"], "action": "straight"} for o in KEY_OBJECTS]), (1.0, 1.0, 0.0, 1.0)),
    # 1 m lateral error on every waypoint
    (answer(planning=[[1.0, y] for _, y in FUTURE]), (1.0, 1.0, 1.0, 2 / (1 + math.e))),
    # 5 waypoints for a 6-waypoint benchmark: a format failure, gated to 0 everywhere
    (answer(planning=FUTURE[:5]), (0.0, 0.0, 0.0, 0.0)),
]


@pytest.mark.parametrize(("text", "expected"), REWARD_CASES)
def test_components(text, expected):
    got = tuple(REWARDS[name]([text], **columns(1))[0] for name in NAMES)
    assert got == pytest.approx(expected)


def test_conversational_equals_plain():
    texts = [PERFECT, answer(planning=[[1.0, y] for _, y in FUTURE]), "junk"]
    convo = [[{"role": "assistant", "content": t}] for t in texts]
    for name in NAMES:
        assert REWARDS[name](convo, **columns(3)) == REWARDS[name](texts, **columns(3))


def test_extra_trl_kwargs_are_ignored():
    # TRL passes prompts, completion_ids, trainer_state and every dataset column
    cols = columns(1, sample_id="s", source="nuscenes")
    out = REWARDS["planning"]([PERFECT], prompts=["p"], completion_ids=[[1, 2]], trainer_state=None, **cols)
    assert out == [1.0]


def test_format_gate():
    # malformed planning JSON: with the gate every component is 0; without it perception/prediction still score
    broken = answer().replace("]]</answer_planning>", "]</answer_planning>")
    cols = columns(1)
    gated = [PerceptionReward(format_gate=True), PredictionReward(format_gate=True), PlanningReward()]
    open_ = [
        PerceptionReward(format_gate=False),
        PredictionReward(format_gate=False),
        PlanningReward(format_gate=False),
    ]
    assert [r([broken], **cols)[0] for r in gated] == [0.0, 0.0, 0.0]
    assert [r([broken], **cols)[0] for r in open_] == [1.0, 1.0, 0.0]
    assert FormatReward()([broken], **cols) == [0.0]


def test_total_is_zero_when_format_fails():
    # the hard gate zeroes the weighted total; a perfect answer scores the weight sum
    funcs, weights = build_rewards(_cfg())
    total = TotalReward(funcs, weights)
    assert total(["<think_perception>"], **columns(1)) == [0.0]
    assert total([PERFECT], **columns(1)) == [pytest.approx(10.0)]


def _cfg(**kw) -> RewardsConfig:
    base = dict(
        weights=RewardWeightsConfig(format=1.0, perception=2.0, prediction=2.0, planning=5.0, pdms=5.0),
        l2_max=5.0,
        iou_threshold=0.5,
        format_gate=True,
        pdms_version="v1",
    )
    return RewardsConfig(**{**base, **kw})


def test_build_rewards_from_params():
    # params reach the callables; names are what TRL logs; PDMS only with metric cases
    funcs, weights = build_rewards(_cfg(l2_max=2.0, iou_threshold=0.3, format_gate=False))
    assert [get_callable_name(f) for f in funcs] == list(NAMES)
    assert weights == [1.0, 2.0, 2.0, 5.0]
    assert funcs[3].l2_max == 2.0 and funcs[1].iou_threshold == 0.3 and not funcs[2].format_gate
    funcs, weights = build_rewards(_cfg(), pdms_cases={})
    assert get_callable_name(funcs[-1]) == "pdms" and weights[-1] == 5.0


def test_rewards_pickle():
    # parameterised rewards survive pickling (multiprocessing, dataloader workers) with their parameters
    for reward in [*REWARDS.values(), PlanningReward(l2_max=3.0), PdmsReward({"t": {}}, version="v2")]:
        clone = pickle.loads(pickle.dumps(reward))
        assert repr(clone) == repr(reward)
    assert pickle.loads(pickle.dumps(PlanningReward(3.0)))([PERFECT], **columns(1)) == [1.0]


def test_missing_column_names_it():
    with pytest.raises(KeyError, match="key_objects"):
        REWARDS["perception"]([PERFECT], future=[FUTURE])


def test_invalid_params():
    with pytest.raises(ValueError, match="iou_threshold"):
        PerceptionReward(iou_threshold=0.0)
    with pytest.raises(ValueError, match="l2_max"):
        PlanningReward(l2_max=0.0)


@pytest.mark.parametrize("seed", range(10))
def test_invariants(seed):
    # bounded in [0, 1]; perfect = 1; unparsable = 0; planning monotone in the error
    rng = np.random.default_rng(seed)
    direction = rng.normal(size=2)
    direction /= np.linalg.norm(direction)  # unit: the largest error (4 m) stays below L2_max (5 m)
    offsets = [s * direction for s in (0.0, 0.5, 1.0, 2.0, 4.0)]
    texts = [answer(planning=[[x + o[0], y + o[1]] for x, y in FUTURE]) for o in offsets]
    garbage = PERFECT[: int(rng.integers(0, len(PERFECT) - 1))]
    for name in NAMES:
        values = REWARDS[name]([*texts, garbage], **columns(len(texts) + 1))
        assert all(0.0 <= v <= 1.0 for v in values)
        assert values[0] == 1.0 and values[-1] == 0.0
    plan = REWARDS["planning"](texts, **columns(len(texts)))
    assert all(a > b for a, b in pairwise(plan))


# ---- PDMS --------------------------------------------------------------------------------------------------------

NAVSIM_FUTURE = [[0.0, 2.0 * k] for k in range(1, 9)]


class FakeScorer:
    """Records calls; score = 1 - |lateral end offset| / 10 (NAVSIM frame: y left)."""

    def __init__(self):
        self.calls = []

    def __call__(self, case, poses, version, human_penalty_filter):
        self.calls.append((case["token"], np.asarray(poses).shape, version, human_penalty_filter))
        return {"score": max(0.0, 1.0 - abs(float(poses[-1][1])) / 10.0), "nc": 1.0}


def test_pdms_reward_scores_each_trajectory_alone():
    scorer = FakeScorer()
    reward = PdmsReward({"c1": {"token": "c1"}}, scorer, version="v2", human_penalty_filter=True)
    texts = [answer(planning=NAVSIM_FUTURE), answer(planning=[[2.0, y] for _, y in NAVSIM_FUTURE]), "junk", PERFECT]
    cols = {
        "source": ["navsim", "navsim", "navsim", "nuscenes"],
        "metric_ref": ["c1", "c1", "c1", "n1"],
        "future": [NAVSIM_FUTURE] * 3 + [FUTURE],
        "key_objects": [KEY_OBJECTS] * 4,
    }
    out = reward(texts, **cols)
    # perfect -> 1; 2 m right -> 0.8; unparsable NAVSIM answer -> 0; nuScenes sample -> None (not applicable)
    assert out[0] == pytest.approx(1.0) and out[1] == pytest.approx(0.8) and out[2] == 0.0 and out[3] is None
    assert scorer.calls == [("c1", (8, 3), "v2", True)] * 2  # one call per trajectory, never batched


def test_pdms_reward_missing_case():
    reward = PdmsReward({}, FakeScorer())
    with pytest.raises(KeyError, match="zz"):
        reward([answer(planning=NAVSIM_FUTURE)], source=["navsim"], metric_ref=["zz"], future=[NAVSIM_FUTURE])


POSE_CASES = [
    # straight ahead: x fwd, heading 0
    ([[0.0, 1.0], [0.0, 2.0]], [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]),
    # drifting left (answer x < 0): NAVSIM y > 0, heading > 0
    ([[-1.0, 1.0]], [[1.0, 1.0, math.pi / 4]]),
    # standing still keeps heading 0
    ([[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
    # explicit headings are kept
    ([[0.0, 1.0, 0.2]], [[1.0, 0.0, 0.2]]),
]


@pytest.mark.parametrize(("points", "poses"), POSE_CASES)
def test_answer_to_navsim_poses(points, poses):
    assert answer_to_navsim_poses(points) == pytest.approx(np.array(poses))


def test_answer_to_navsim_poses_has_no_negative_zero():
    # straight ahead: NAVSIM y = -x and the heading atan2(-dx, dy) are both -0.0 before the + 0.0
    poses = answer_to_navsim_poses([[0.0, 1.0], [0.0, 2.0]])
    assert poses.tolist() == [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]
    assert not np.signbit(poses).any()
    assert not np.signbit(answer_to_navsim_poses([[0.0, 1.0, 0.0]])).any()  # with a heading given


def test_answer_to_navsim_poses_computes_in_float64():
    # float32 waypoints give the poses of their float64 widening, bit for bit: the travel headings come from
    # float64 steps (a float32 step 0.3f - 0.1f rounds, and moves the second heading by ~3e-9 rad)
    p32 = np.array([[0.1, 1.0], [0.3, 3.7]], dtype=np.float32)
    got = answer_to_navsim_poses(p32)
    assert got.dtype == np.float64
    assert np.array_equal(got, answer_to_navsim_poses(p32.astype(np.float64)))
    # integer waypoints (x, y, heading) are widened to float exactly (no float32 step to round)
    assert answer_to_navsim_poses([[0, 1, 0], [1, 2, 1]]).tolist() == [[1.0, 0.0, 0.0], [2.0, -1.0, 1.0]]


def test_load_metric_cases(tmp_path):
    from tests.unit.metrics.pdms_scenes import base_case

    path = tmp_path / "cases.jsonl"
    path.write_text(json.dumps(base_case(token="a")) + "\n\n" + json.dumps(base_case(token="b")) + "\n")
    assert sorted(load_metric_cases(path)) == ["a", "b"]
    path.write_text(json.dumps(base_case(token="a")) + '\n{"token": "b"}\n')  # the second case is incomplete
    with pytest.raises(ValueError, match="cases.jsonl:2"):
        load_metric_cases(path)


def test_pdms_reward_in_worker_processes():
    # processes > 1 gives the same scores as in-process scoring, in the completions' order
    texts = [answer(planning=[[float(k), y] for _, y in NAVSIM_FUTURE]) for k in range(6)] + ["junk"]
    cols = {"source": ["navsim"] * 7, "metric_ref": ["c1"] * 7, "future": [NAVSIM_FUTURE] * 7}
    serial = PdmsReward({"c1": {"token": "c1"}}, lateral_scorer)(texts, **cols)
    pooled = PdmsReward({"c1": {"token": "c1"}}, lateral_scorer, processes=2)
    try:
        assert pooled(texts, **cols) == serial == pytest.approx([1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.0])
        assert pickle.loads(pickle.dumps(pooled))._pool is None  # the pool never travels
    finally:
        pooled.close()


def test_build_rewards_passes_the_pdms_processes():
    funcs, _ = build_rewards(_cfg(), pdms_cases={"c1": {"token": "c1"}}, pdms_processes=3)
    assert funcs[-1].__name__ == "pdms" and funcs[-1].processes == 3


# The rewards' IoU >= 0.5 boundary end to end (text -> parse -> match): the car's box 50 x 60 is cut to the height
# h, so IoU = h / 60; the pedestrian stays exact (IoU 1). With both TPs, perception = mean IoU = (1 + h / 60) / 2.
CAR_CUT = [
    (29.94, 0.5),  # IoU 0.499: just below, the car is no TP: mean IoU 1 x (0.5 P + 0.5 R) = 1 x (1/4 + 1/4)
    (30.0, 0.75),  # IoU 0.5 exactly: a TP (>=, not >): mean IoU 0.75, P = R = 1
    (30.06, 0.7505),  # IoU 0.501: just above
]


@pytest.mark.parametrize(("height", "perception"), CAR_CUT)
def test_iou_threshold_boundary(height, perception):
    car = dict(KEY_OBJECTS[0], bbox_2d=[10.0, 20.0, 60.0, 20.0 + height])
    objs = [car, KEY_OBJECTS[1]]
    text = answer([{"bbox_2d": o["bbox_2d"], "label": o["label"]} for o in objs])
    assert PerceptionReward()([text], **columns(1)) == pytest.approx([perception])


# ---- reprs, names and the build defaults (what TRL logs and the run records show) ----------------------------------


def test_reprs_and_names():
    # the repr names the reward and its parameters; a PDMS reward shows how many cases it holds, not the cases
    assert repr(FormatReward()) == "FormatReward()"
    assert repr(PdmsReward()) == "PdmsReward(cases=None, version='v1', human_penalty_filter=False)"
    assert repr(PdmsReward({"a": {}, "b": {}}, version="v2", human_penalty_filter=True)) == (
        "PdmsReward(cases=<2 cases>, version='v2', human_penalty_filter=True)"
    )
    assert TotalReward([FormatReward()], [1.0]).__name__ == "total"


def test_total_reward_needs_a_weight_per_reward():
    with pytest.raises(ValueError, match="^1 rewards but 2 weights$"):
        TotalReward([FormatReward()], [1.0, 2.0])


def test_build_rewards_defaults():
    # the gate reaches every gated reward (True, not just truthy); PDMS scores in-process unless asked otherwise
    funcs, _ = build_rewards(_cfg(), pdms_cases={"c1": {"token": "c1"}})
    assert [f.format_gate for f in funcs[1:]] == [True, True, True, True]
    assert funcs[-1].processes == 1


def test_build_rewards_passes_every_pdms_param():
    # cases, scorer, version and the gate (off here, against the constructors' default) reach the PDMS reward
    cases = {"c1": {"token": "c1"}}
    funcs, _ = build_rewards(_cfg(format_gate=False, pdms_version="v2"), pdms_cases=cases, pdms_scorer=lateral_scorer)
    assert [f.format_gate for f in funcs[1:]] == [False, False, False, False]
    pdms = funcs[-1]
    assert (pdms.cases, pdms.scorer, pdms.version) == (cases, lateral_scorer, "v2")


def test_default_rewards_are_gated():
    # a broken perception section: the default (gated) rewards give every section 0; ungated, the rest still scores
    broken = answer().replace("}]</answer_perception>", "}</answer_perception>")
    cols = columns(1)
    assert [R()([broken], **cols) for R in (PerceptionReward, PredictionReward, PlanningReward)] == [[0.0]] * 3
    assert PlanningReward(format_gate=False)([broken], **cols) == [1.0]
    assert PredictionReward(format_gate=False)([broken], **cols) == [1.0]


def test_default_gate_zeroes_a_good_section():
    # the gate is on by default for each reward, seen where its own section is good and another one is broken:
    # a broken plan zeroes a perfect perception (and prediction); a broken perception zeroes a perfect plan
    broken_plan = PERFECT.replace("]]</answer_planning>", "]</answer_planning>")
    cols = columns(1)
    for R in (PerceptionReward, PredictionReward):
        assert R()([broken_plan], **cols) == [0.0]
        assert R(format_gate=False)([broken_plan], **cols) == [1.0]
    broken_perception = PERFECT.replace("}]</answer_perception>", "}</answer_perception>")
    assert PlanningReward()([broken_perception], **cols) == [0.0]


def test_an_unparsable_completion_does_not_end_the_batch():
    # a 0 for the junk, then the next completion is still scored
    for name in NAMES:
        assert REWARDS[name](["junk", PERFECT], **columns(2)) == [0.0, 1.0]


def test_format_reward_without_future_column():
    # no future column: no waypoint count is required
    assert FormatReward()([answer(planning=[[0.0, 1.0]])]) == [1.0]


def test_parameter_bounds():
    # IoU threshold in (0, 1]: 1.0 allowed, above it not; any l2_max > 0 allowed, 0.5 m included
    assert PerceptionReward(iou_threshold=1.0).iou_threshold == 1.0
    with pytest.raises(ValueError, match=r"iou_threshold must be in \(0, 1\], got 1.5"):
        PredictionReward(iou_threshold=1.5)
    assert PlanningReward(l2_max=0.5)([answer(planning=[[10.0, y] for _, y in FUTURE])], **columns(1)) == [
        pytest.approx(2 / (1 + math.exp(0.5)))
    ]


def test_planning_reward_clips_at_l2_max():
    # a 10 m error scores as 5 m (L2_max): 2 / (1 + e^5)
    far = answer(planning=[[10.0, y] for _, y in FUTURE])
    assert PlanningReward()([far], **columns(1)) == [pytest.approx(2 / (1 + math.exp(5.0)))]


def test_column_errors_name_the_reward():
    with pytest.raises(KeyError, match="reward 'prediction' needs the dataset column 'key_objects'"):
        PredictionReward()([PERFECT], future=[FUTURE])
    with pytest.raises(KeyError, match="reward 'planning' needs the dataset column 'future'"):
        PlanningReward()([PERFECT], future=None)
    with pytest.raises(ValueError, match="reward 'perception': column 'key_objects' has 2 values for 1 completions"):
        PerceptionReward()([PERFECT], key_objects=[KEY_OBJECTS] * 2, future=[FUTURE])


# ---- the default PDMS scorer and the worker entry point ------------------------------------------------------------


def test_pdms_reward_default_scorer_is_the_pdm_score():
    # without a scorer, the reward is metrics.pdms.score with the reward's version and human filter
    from autodrive_p3.metrics.pdms import score
    from tests.unit.metrics.pdms_scenes import base_case

    case = base_case(token="c1")
    text = answer(planning=NAVSIM_FUTURE)
    cols = {"source": ["navsim"], "metric_ref": ["c1"], "future": [NAVSIM_FUTURE]}
    poses = answer_to_navsim_poses(NAVSIM_FUTURE)
    got = PdmsReward({"c1": case}, version="v2", human_penalty_filter=True)([text], **cols)
    assert got == [score(case, poses, version="v2", human_penalty_filter=True)["score"]]
    with pytest.raises(ValueError, match="navsim v2 only"):  # the filter reaches the scorer (v1 has none)
        PdmsReward({"c1": case}, version="v1", human_penalty_filter=True)([text], **cols)


def test_pdms_worker_score_in_process():
    # the pool workers' entry point (mutmut cannot see coverage inside the spawned workers): the context's scorer,
    # or the PDM score when it is None, on the job's case, with the job's version and filter
    from autodrive_p3.metrics.pdms import score
    from autodrive_p3.rewards.functions import _pdms_worker_score
    from tests.unit.metrics.pdms_scenes import base_case

    poses = answer_to_navsim_poses([[2.0, y] for _, y in NAVSIM_FUTURE])  # 2 m right: NAVSIM y = -2
    calls = []

    def scorer(case, poses, version, human_penalty_filter):
        calls.append((case["token"], version, human_penalty_filter))
        return {"score": 0.25}

    context = {"cases": {"c1": {"token": "c1"}, "c2": {"token": "c2"}}, "scorer": scorer}
    assert _pdms_worker_score(context, ("c2", poses, "v2", True)) == 0.25
    assert calls == [("c2", "v2", True)]
    case = base_case(token="c1")
    got = _pdms_worker_score({"cases": {"c1": case}, "scorer": None}, ("c1", poses, "v2", False))
    assert got == score(case, poses, version="v2")["score"]


@pytest.mark.parametrize("reward", [PerceptionReward, PredictionReward])
def test_iou_threshold_reaches_the_score(reward):
    # the car cut to IoU 0.4: a TP at threshold 0.3 (mean IoU 0.7 over both objects), none at the default 0.5
    car = dict(KEY_OBJECTS[0], bbox_2d=[10.0, 20.0, 60.0, 44.0])
    text = answer(
        [{"bbox_2d": o["bbox_2d"], "label": o["label"]} for o in (car, KEY_OBJECTS[1])],
        [{"bbox_2d": o["bbox_2d"], "action": o["action"]} for o in (car, KEY_OBJECTS[1])],
    )
    at_03, at_05 = reward(iou_threshold=0.3)([text], **columns(1)), reward()([text], **columns(1))
    assert at_03 == [pytest.approx(0.7)] and at_05 == [pytest.approx(0.5)]


def test_pdms_reward_column_errors_and_waypoint_count():
    reward = PdmsReward({"c1": {"token": "c1"}}, FakeScorer())
    text = answer(planning=NAVSIM_FUTURE[:7])
    with pytest.raises(KeyError, match="reward 'pdms' needs the dataset column 'source'"):
        reward([text], metric_ref=["c1"])
    with pytest.raises(KeyError, match="reward 'pdms' needs the dataset column 'metric_ref'"):
        reward([text], source=["navsim"])
    # 7 waypoints where the future has 8: a format failure, 0, never scored
    assert reward([text], source=["navsim"], metric_ref=["c1"], future=[NAVSIM_FUTURE]) == [0.0]
    assert reward.scorer.calls == []


def test_pdms_reward_bad_arguments():
    # the messages name the argument and the value given
    with pytest.raises(ValueError, match=r"^version must be 'v1' or 'v2', got 'v3'$"):
        PdmsReward(version="v3")
    with pytest.raises(ValueError, match=r"^processes must be >= 1, got 0$"):
        PdmsReward(processes=0)
    assert PdmsReward(processes=1).processes == 1


def test_pdms_reward_close_stops_the_pool():
    class Pool:
        closed = 0

        def close(self):
            self.closed += 1

    reward, pool = PdmsReward(), Pool()
    reward._pool = pool
    reward.close()
    reward.close()  # a second close is a no-op
    assert pool.closed == 1 and reward._pool is None


def test_pdms_reward_sample_order_gate_and_cases():
    reward = PdmsReward({"c1": {"token": "c1"}}, FakeScorer())
    good = answer(planning=NAVSIM_FUTURE)
    # a nuScenes sample first does not end the batch; no future column: no waypoint count required
    assert reward([PERFECT, good], source=["nuscenes", "navsim"], metric_ref=["n1", "c1"]) == [None, 1.0]
    # gated by default: a broken perception section zeroes a NAVSIM answer whose plan parsed
    broken = good.replace("}]</answer_perception>", "}</answer_perception>")
    assert reward([broken], source=["navsim"], metric_ref=["c1"]) == [0.0]
    # no cases at all: the error names the metric_ref
    with pytest.raises(KeyError, match="no metric case for metric_ref 'c1'"):
        PdmsReward()([good], source=["navsim"], metric_ref=["c1"])


@pytest.mark.parametrize(("processes", "n_jobs", "pooled"), [(2, 2, True), (2, 1, False), (1, 2, False)])
def test_pdms_reward_uses_the_pool_for_two_jobs_or_more(monkeypatch, processes, n_jobs, pooled):
    # the pool only when processes > 1 and at least two trajectories to score (one is cheaper in-process)
    import autodrive_p3.rewards.functions as functions

    used = []

    class Pool:
        def __init__(self, processes, cases, scorer):
            self.context = {"cases": cases, "scorer": scorer}

        def map(self, fn, jobs):
            used.append(len(jobs))
            return [fn(self.context, job) for job in jobs]

    monkeypatch.setattr(functions, "PdmsPool", Pool)
    reward = PdmsReward({"c1": {"token": "c1"}}, lateral_scorer, processes=processes)
    texts = [answer(planning=NAVSIM_FUTURE)] * n_jobs
    assert reward(texts, source=["navsim"] * n_jobs, metric_ref=["c1"] * n_jobs) == [1.0] * n_jobs
    assert used == ([n_jobs] if pooled else [])
