"""training/adaptive.py: the warm start's target mix, the reward set and the GRPO params it trains with."""

from __future__ import annotations

import dataclasses

import pytest

from autodrive_p3.answer import thinks
from autodrive_p3.config import load_params
from autodrive_p3.training.adaptive import VARIANT, adaptive_rewards, grpo_params, mixed_targets
from autodrive_p3.training.grpo import grpo_args
from tests.conftest import REPO_ROOT
from tests.factories import make_samples


@pytest.fixture(scope="module")
def params():
    return load_params(REPO_ROOT / "params.yaml")


@pytest.fixture
def samples(tmp_path):
    # every sample reasons in its CoT, so a detailed target always thinks
    return [dataclasses.replace(s, think_planning="Keep the lane.") for s in make_samples(tmp_path, "nuscenes", 8)]


@pytest.mark.parametrize(("fraction", "detailed"), [(0.0, 0), (0.5, 4), (0.3, 2), (1.0, 8)])
def test_the_mix_has_round_fraction_n_detailed_targets(samples, fraction, detailed):
    targets = mixed_targets(samples, fraction, seed=0)
    assert sum(bool(thinks(t)) for t in targets) == detailed and all(thinks(t) is not None for t in targets)


def test_the_mix_is_seeded(samples):
    assert mixed_targets(samples, 0.5, seed=0) == mixed_targets(samples, 0.5, seed=0)
    assert mixed_targets(samples, 0.5, seed=0) != mixed_targets(samples, 0.5, seed=1)


def test_rewards_are_the_p3_terms_then_the_adaptive_term_and_the_think_curve(params):
    funcs, weights = adaptive_rewards(params)
    assert [f.__name__ for f in funcs] == ["format", "perception", "prediction", "planning", "adaptive", "thinks"]
    w = params.rewards.weights
    assert weights == [w.format, w.perception, w.prediction, w.planning, params.adaptive.bonus, 0.0]


def test_grpo_params_run_the_adaptive_trainer_through_trl(params, tmp_path):
    g = grpo_params(params)
    assert g.grpo.resolve(VARIANT).trainer == params.adaptive.grpo and g.grpo.sources == params.adaptive.sources
    args = grpo_args(g, VARIANT, tmp_path, [1.0] * 6, completion_budget=99)  # TRL's own checks run
    assert (args.num_generations, args.max_completion_length) == (params.adaptive.grpo["num_generations"], 99)
    assert g.grpo.mode == "auto" and not g.grpo.measure_kl and g.grpo.eval_samples == 0
