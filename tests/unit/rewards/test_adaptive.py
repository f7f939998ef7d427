"""The adaptive-mode reward term: hand-made groups at, just below and just above the margin; TRL's signature."""

from __future__ import annotations

import pickle

import pytest
from trl.trainer.utils import get_callable_name

from autodrive_p3.answer import P3Answer, render
from autodrive_p3.config import RewardsConfig, RewardWeightsConfig
from autodrive_p3.rewards import AdaptiveReward, ThinksReward, adaptive_bonus, build_rewards
from autodrive_p3.rewards.adaptive import normalized_total

F, D, X = False, True, None  # a fast answer, a detailed one, an unparsable one
EPS = 1e-9
# margin 0.25 and rewards that are exact binary fractions: "at the margin" is an exact tie, not a rounding accident
M = 0.25


@pytest.mark.parametrize(
    ("rewards", "thinking", "expected"),
    [
        # f = 0.5, d = 0.75: fast exactly at d - margin wins (inclusive), reasoning did not gain more than the margin
        ([0.5, 0.75], [F, D], [1.0, 0.0]),
        # f just below d - margin: reasoning gains more than the margin, the detailed answer wins
        ([0.5 - EPS, 0.75], [F, D], [0.0, 1.0]),
        # f just above d - margin: fast wins
        ([0.5 + EPS, 0.75], [F, D], [1.0, 0.0]),
        # d just above f + margin: the detailed answer wins; d exactly f + margin is the tie above (fast)
        ([0.5, 0.75 + EPS], [F, D], [0.0, 1.0]),
        # fast better than detailed: fast wins whatever the margin
        ([0.9, 0.1], [F, D], [1.0, 0.0]),
        # means, not bests: fast 0.5 and 0.5 (f = 0.5), detailed 1.0 and 0.5 (d = 0.75): the tie, fast wins;
        # by the best detailed answer (1.0) reasoning would have won
        ([0.5, 0.5, 1.0, 0.5], [F, F, D, D], [1.0, 1.0, 0.0, 0.0]),
        # no detailed answer in the group: every fast one gets the bonus (a constant: no advantage)
        ([0.1, 0.9], [F, F], [1.0, 1.0]),
        # no fast answer: no detailed one gets it (nothing shows that reasoning paid)
        ([0.1, 0.9], [D, D], [0.0, 0.0]),
        # unparsable answers get 0 and enter neither mean (the 0.0 would have pulled f down to 0.25, d wins then)
        ([0.5, 0.0, 0.75], [F, X, D], [1.0, 0.0, 0.0]),
        ([0.0, 0.0], [X, X], [0.0, 0.0]),
    ],
)
def test_bonus_of_one_group(rewards, thinking, expected):
    assert adaptive_bonus(rewards, thinking, ["scene"] * len(rewards), M) == expected


def test_groups_are_compared_per_scene():
    # scene a: reasoning wins by 0.5; scene b: fast wins. The scenes do not mix.
    rewards = [0.25, 0.75, 0.5, 0.5]
    assert adaptive_bonus(rewards, [F, D, F, D], ["a", "a", "b", "b"], M) == [0.0, 1.0, 1.0, 0.0]
    assert adaptive_bonus(rewards, [F, D, F, D], ["a"] * 4, M) == [1.0, 0.0, 1.0, 0.0]  # one group: f = d


def test_margin_zero_prefers_fast_on_ties_only():
    assert adaptive_bonus([0.5, 0.5], [F, D], ["s", "s"], 0.0) == [1.0, 0.0]
    assert adaptive_bonus([0.5, 0.5 + EPS], [F, D], ["s", "s"], 0.0) == [0.0, 1.0]


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="2 rewards, 1 choices and 2 group keys"):
        adaptive_bonus([0.1, 0.2], [F], ["a", "a"], M)
    with pytest.raises(ValueError, match="margin must be >= 0"):
        adaptive_bonus([0.1], [F], ["a"], -0.1)
    with pytest.raises(ValueError, match="margin must be in"):
        AdaptiveReward([], [], 1.5)


FUTURE = [[0.0, 2.0 * k] for k in range(1, 7)]


def text(plan_error: float = 0.0, reasoning: str = "") -> str:
    plan = tuple((plan_error, y) for _, y in FUTURE)
    return render(P3Answer(reasoning, (), "", (), reasoning, plan))


def columns(sample_ids):
    n = len(sample_ids)
    return {"sample_id": list(sample_ids), "future": [FUTURE] * n, "key_objects": [[]] * n, "source": ["nuscenes"] * n}


def p3():
    return build_rewards(RewardsConfig(RewardWeightsConfig(1, 2, 2, 5, 5), 5.0, 0.5, True, "v1"))


def test_trl_reward_scores_real_completions():
    funcs, weights = p3()
    reward = AdaptiveReward(funcs, weights, margin=0.05)
    assert get_callable_name(reward) == "adaptive"
    pickle.loads(pickle.dumps(reward))  # picklable, as the other rewards (multi-process launches)
    # scene a: the detailed answer plans exactly, the fast one 2 m off -> reasoning wins by far more than 0.05;
    # scene b: both exact -> fast wins; the garbage answer gets 0
    completions = [text(2.0), text(0.0, "a car ahead"), text(0.0), text(0.0, "clear road"), "no tags"]
    got = reward(completions, **columns(["a", "a", "b", "b", "b"]))
    assert got == [0.0, 1.0, 1.0, 0.0, 0.0]
    assert ThinksReward()(completions, **columns("aabbb")) == [0.0, 1.0, 0.0, 1.0, 0.0]
    conversational = [[{"role": "assistant", "content": c}] for c in completions]
    assert reward(conversational, **columns(["a", "a", "b", "b", "b"])) == got


def test_a_wrong_waypoint_count_is_unparsable():
    funcs, weights = p3()
    short = render(P3Answer("", (), "", (), "", ((0.0, 2.0),)))
    assert ThinksReward()([short], **columns(["a"])) == [0.0]
    assert AdaptiveReward(funcs, weights, 0.05)([short, text(0.0)], **columns("aa")) == [0.0, 1.0]


def test_the_sample_id_column_is_required():
    funcs, weights = p3()
    cols = columns(["a"])
    del cols["sample_id"]
    with pytest.raises(KeyError, match="needs the dataset column 'sample_id'"):
        AdaptiveReward(funcs, weights, 0.05)([text()], **cols)


def test_means_not_sums():
    # two fast answers at 0.25 (f = 0.25, their sum times their count would be 1.0) and a detailed one at 1.0:
    # reasoning gains 0.75 > 0.25, so the detailed answer wins
    assert adaptive_bonus([0.25, 0.25, 1.0], [F, F, D], ["s"] * 3, M) == [0.0, 0.0, 1.0]


def _fixed(*values):
    """A reward term that returns ``values`` whatever the completions (None: it does not apply)."""
    return lambda completions, **columns: list(values)


def test_normalized_total():
    # weights 1 and 3: completion 0 gets both terms, 1 only the first, 2 none
    funcs = [_fixed(1.0, 0.5, None), _fixed(0.0, None, None)]
    assert normalized_total(funcs, [1.0, 3.0], ["a", "b", "c"]) == [0.25, 0.5, 0.0]  # (1*1 + 3*0) / 4; 0.5 / 1
    assert normalized_total(funcs, [2.0, 2.0], ["a", "b", "c"]) == [0.5, 0.5, 0.0]
    with pytest.raises(ValueError, match=r"^2 rewards but 1 weights$"):
        normalized_total(funcs, [1.0], ["a", "b", "c"])


def test_margin_bounds_and_messages():
    funcs, weights = p3()
    assert AdaptiveReward(funcs, weights, 0.0).margin == 0.0  # both ends allowed
    assert AdaptiveReward(funcs, weights, 1.0).margin == 1.0
    with pytest.raises(ValueError, match=r"^margin must be in \[0, 1\] \(a normalized reward\), got -0.1$"):
        AdaptiveReward(funcs, weights, -0.1)
    n = len(funcs)
    with pytest.raises(ValueError, match=rf"^{n} rewards but {n - 1} weights$"):
        AdaptiveReward(funcs, weights[:-1], 0.1)
    with pytest.raises(ValueError, match=r"^margin must be >= 0, got -0.1$"):
        adaptive_bonus([0.1], [F], ["a"], -0.1)


def test_names_and_reprs():
    funcs, weights = p3()
    assert get_callable_name(ThinksReward()) == "thinks"
    assert repr(ThinksReward()) == "ThinksReward()"
    assert repr(AdaptiveReward(funcs, weights, 0.05)) == f"AdaptiveReward({len(funcs)} terms, margin=0.05)"


def test_the_future_column_sets_the_waypoint_count():
    # a detailed answer with one waypoint: unparsable against a 6-step future, a detailed answer without the column
    funcs, weights = p3()
    short = render(P3Answer("", (), "", (), "keep lane", ((0.0, 2.0),)))
    assert ThinksReward()([short], **columns(["a"])) == [0.0]
    without = {k: v for k, v in columns(["a"]).items() if k != "future"}
    assert ThinksReward()([short], **without) == [1.0]
    # no future column: the adaptive term parses without a count too (the planning reward then has no target, so the
    # fixed terms below stand in for the P3 rewards)
    reward = AdaptiveReward([_fixed(1.0, 0.0)], [1.0], 0.05)
    assert reward([short, text(0.0)], **without | {"sample_id": ["a", "a"]}) == [1.0, 0.0]
