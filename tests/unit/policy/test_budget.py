"""Generation budgets derived from the training answers (evaluate max_new_tokens, GRPO max_completion_length)."""

from __future__ import annotations

import dataclasses

import pytest

from autodrive_p3.answer import target_text
from autodrive_p3.config import load_params
from autodrive_p3.policy.budget import answer_budget, resolve_budget, sample_budget
from autodrive_p3.policy.tiny import train_tokenizer
from tests.factories import make_samples


@pytest.fixture(scope="module")
def samples(tmp_path_factory):
    return make_samples(tmp_path_factory.mktemp("data"), "nuscenes", 3)


@pytest.fixture(scope="module")
def tokenizer(samples):
    return train_tokenizer([target_text(s, "fast") for s in samples] * 3, vocab_size=600)


def test_budget_covers_the_longest_answer_with_its_eos_and_margin(tokenizer, samples):
    longest = max(len(tokenizer(target_text(s, "fast") + "<|im_end|>").input_ids) for s in samples)
    budget = sample_budget(tokenizer, samples, "fast")
    assert budget == -(-longest * 5 // 4)  # ceil(1.25 x longest)
    assert budget > longest


def test_a_set_value_wins_and_zero_derives(tokenizer, samples):
    assert resolve_budget(7, tokenizer, samples, "fast") == 7
    assert resolve_budget(0, tokenizer, samples, "fast") == sample_budget(tokenizer, samples, "fast")


def test_no_answers_is_an_error(tokenizer):
    with pytest.raises(ValueError, match="no answers"):
        answer_budget(tokenizer, [])


def test_zero_budget_in_params_is_allowed_but_negative_is_not():
    gen = load_params().evaluate.generation
    assert dataclasses.replace(gen, max_new_tokens=0).max_new_tokens == 0
    with pytest.raises(ValueError, match="max_new_tokens"):
        dataclasses.replace(gen, max_new_tokens=-1)


def test_the_adaptive_budget_is_the_detailed_one(tokenizer, samples):
    # an adaptive answer may reason: its budget must hold the longest detailed answer
    assert sample_budget(tokenizer, samples, "adaptive") == sample_budget(tokenizer, samples, "detailed")
    assert sample_budget(tokenizer, samples, "detailed") > sample_budget(tokenizer, samples, "fast")
    with pytest.raises(ValueError, match="mode must be one of"):
        sample_budget(tokenizer, samples, "slow")
