"""training/distill.py: the rejection filter (threshold boundaries, fast targets), normalized rewards, mode check."""

from __future__ import annotations

import pytest

from autodrive_p3.answer import parse, target_text
from autodrive_p3.config import load_params
from autodrive_p3.policy.trained_mode import ModeMismatchError, write_trained_mode
from autodrive_p3.rewards import build_rewards
from autodrive_p3.training.distill import (
    distill_mode,
    empty_thinks,
    normalized_rewards,
    rejection_filter,
    repeat,
    rows_of,
)
from tests.factories import REPO_ROOT, make_sample


@pytest.fixture
def sample(tmp_path):
    return make_sample(tmp_path, "nuscenes", 0)  # index 0 carries think texts


def test_empty_thinks_keeps_the_answer_sections_verbatim(sample):
    detailed = target_text(sample, "detailed")
    assert not parse(detailed).is_fast
    fast = empty_thinks(detailed)
    assert fast == target_text(sample, "fast")  # exactly the paper's fast format of the same answer
    spaced = detailed.replace('"car"', '"car" ')  # whatever the teacher wrote in an answer section stays
    assert '"car" ' in empty_thinks(spaced)
    with pytest.raises(ValueError, match="not a well-formed P3 answer"):
        empty_thinks("<think_perception>x</think_perception>")


def test_normalized_rewards_leave_out_the_terms_that_do_not_apply(sample):
    cfg = load_params(REPO_ROOT / "params.yaml").rewards
    funcs, weights = build_rewards(cfg)
    perfect = target_text(sample, "fast")
    got = normalized_rewards(funcs, weights, [perfect, "no answer"], rows_of([sample, sample]))
    assert got == [pytest.approx(1.0), 0.0]
    none_term = [lambda completions, **kw: [None] * len(completions)]  # PDMS on a nuScenes row: not applicable
    assert normalized_rewards(none_term + funcs, [5.0, *weights], [perfect], rows_of([sample])) == [pytest.approx(1.0)]
    with pytest.raises(ValueError, match="1 rewards but 2 weights"):
        normalized_rewards(funcs[:1], [1.0, 2.0], [perfect], rows_of([sample]))


def test_rejection_filter_threshold_is_inclusive_and_unparsable_answers_never_pass(sample):
    good = target_text(sample, "detailed")
    texts = [good, good, "garbage", good]
    rewards = [0.5, 0.5 - 1e-9, 0.99, 1.0]
    result = rejection_filter([sample] * 4, texts, rewards, 0.5, "detailed")
    assert [k.reward for k in result.kept] == [0.5, 1.0]  # at the threshold: kept; just below: dropped
    assert all(k.target == good for k in result.kept)  # detailed: the answer whole
    m = result.metrics(prompts=1)
    assert m["kept_fraction"] == 0.5 and m["parsed_fraction"] == 0.75 and m["prompts_with_kept"] == 1.0
    assert m["reward_mean_kept"] == pytest.approx(0.75)
    assert m["reward_mean_all"] == pytest.approx(sum(rewards) / 4)
    assert rejection_filter([sample] * 4, texts, rewards, 1.0, "detailed").metrics(1)["kept"] == 1.0
    assert rejection_filter([sample] * 4, texts, rewards, 0.0, "detailed").metrics(1)["kept"] == 3.0


def test_rejection_filter_empties_the_think_sections_in_fast_mode(sample):
    result = rejection_filter([sample], ["\n" + target_text(sample, "detailed") + " "], [1.0], 0.5, "fast")
    (kept,) = result.kept
    assert kept.target == target_text(sample, "fast") and parse(kept.target).is_fast


def test_a_wrong_waypoint_count_is_not_kept(tmp_path, sample):
    navsim = make_sample(tmp_path, "navsim", 1)
    text = target_text(sample, "fast")  # 6 waypoints: a NAVSIM answer needs 8
    assert rejection_filter([navsim], [text], [1.0], 0.0, "fast").kept == []


def test_repeat_puts_the_draws_of_one_prompt_side_by_side(tmp_path):
    a, b = make_sample(tmp_path, "nuscenes", 0), make_sample(tmp_path, "nuscenes", 1)
    assert [s.sample_id for s in repeat([a, b], 2)] == [a.sample_id] * 2 + [b.sample_id] * 2


def test_distill_mode_refuses_a_detailed_student_from_a_fast_teacher(tmp_path):
    teacher = tmp_path / "grpo" / "p3"
    teacher.mkdir(parents=True)
    assert distill_mode(teacher, "detailed", "distill@detailed") == "detailed"  # no record: any mode
    write_trained_mode(teacher, ["fast"], "grpo.mode")
    assert distill_mode(teacher, "fast", "distill@fast") == "fast"
    with pytest.raises(ModeMismatchError, match=r"distill@detailed is 'detailed'.*fast mode \(grpo.mode, .*sft.mode"):
        distill_mode(teacher, "detailed", "distill@detailed")
    write_trained_mode(teacher, ["detailed"], "grpo.mode")
    assert distill_mode(teacher, "fast", "distill@fast") == "detailed"  # the teacher reasons; fast empties it
    assert distill_mode(teacher, "detailed", "distill@detailed") == "detailed"
