"""answer.answer_mode: the answer format that sizes a prompt mode's token budget (its own file: mutmut resets the
verdicts of every module an edited test file covers, docs/mutation.md)."""

from __future__ import annotations

import pytest

from autodrive_p3.answer import PROMPT_MODES, answer_mode


def test_each_prompt_mode_has_its_longest_answer_format():
    assert {m: answer_mode(m) for m in PROMPT_MODES} == {
        "fast": "fast",
        "detailed": "detailed",
        "adaptive": "detailed",  # adaptive may reason: budgeted as the detailed chain
    }


def test_an_unknown_mode_names_itself_and_the_modes():
    with pytest.raises(ValueError) as e:
        answer_mode("slow")
    assert str(e.value) == f"mode must be one of {PROMPT_MODES}, got 'slow'"
