"""Prompts: the paper's text, the visual token budget, fps metadata; the assistant turn is the answer renderer."""

from __future__ import annotations

import pytest
import torch

from autodrive_p3.answer import target_text
from autodrive_p3.config import load_params
from autodrive_p3.data.prompts import PromptError, encode, messages, prompt_text, visual_tokens
from autodrive_p3.policy.tiny import build_processor, train_tokenizer
from tests.factories import make_sample


@pytest.fixture(scope="module")
def processor():
    tok = train_tokenizer(["<think_planning></think_planning> [[0.1, 2.0]] go straight"] * 10, vocab_size=400)
    return build_processor(tok, load_params().model.tiny.frame_pixels)


@pytest.mark.parametrize(
    ("source", "tokens", "grid"),
    [
        ("nuscenes", 432, [3, 18, 32]),  # 6 frames 448x252: 3 temporal groups x 9 x 16 merged patches
        ("navsim", 288, [2, 12, 48]),  # 4 stitched frames 672x168: 2 groups x 6 x 24
    ],
)
def test_visual_token_budget_and_no_resize(tmp_path, processor, source, tokens, grid):
    s = make_sample(tmp_path, source)
    batch = encode(processor, [s], "fast", tmp_path)
    video_id = processor.tokenizer.convert_tokens_to_ids("<|video_pad|>")
    assert int((batch["input_ids"] == video_id).sum()) == tokens == visual_tokens(s)
    assert batch["video_grid_thw"].tolist() == [grid]  # 14-px patches of the unresized frame
    # 2 frames per temporal group at 2 fps = 1 s; transformers' 24-fps default would give 0.083.
    assert torch.allclose(torch.as_tensor(batch["second_per_grid_ts"]), torch.tensor([1.0]))


def test_paper_prompt_fields(tmp_path):
    s = make_sample(tmp_path, "nuscenes")
    text = prompt_text(s, "detailed")
    assert text.startswith("You are an expert driving assistant.")
    assert "3-second driving video" in text
    assert f"You current vehicle speed is {round(s.speed, 2)} m/s" in text
    assert "Chain-of-Thought" in text
    nav = prompt_text(make_sample(tmp_path, "navsim"), "fast")
    assert "2-second driving video" in nav and "(vx, vy, ax, ay)" in nav and "Chain-of-Thought" not in nav


def test_the_assistant_turn_is_the_answer_renderer(tmp_path):
    s = make_sample(tmp_path, "nuscenes", index=0)
    assert messages(s, "fast", with_answer=True)[-1]["content"][0]["text"] == target_text(s, "fast")


def test_wrong_frame_size_names_the_file(tmp_path, processor):
    s = make_sample(tmp_path, "nuscenes")
    from PIL import Image

    Image.new("RGB", (100, 50)).save(tmp_path / s.frames[2])
    with pytest.raises(PromptError, match=s.frames[2].split("/")[-1]):
        encode(processor, [s], "fast", tmp_path)


def test_the_adaptive_prompt_leaves_the_choice_to_the_model(tmp_path):
    s = make_sample(tmp_path, "nuscenes")
    adaptive, fast, detailed = (prompt_text(s, m) for m in ("adaptive", "fast", "detailed"))
    assert "Decide whether this scene needs reasoning" in adaptive and "Chain-of-Thought" in adaptive
    assert len({adaptive, fast, detailed}) == 3
    # the same format and scene fields: only the thinking instruction differs
    assert adaptive.splitlines()[:2] == fast.splitlines()[:2] and adaptive.splitlines()[-1] == fast.splitlines()[-1]
    with pytest.raises(ValueError, match="mode must be one of"):
        messages(s, "adaptive", with_answer=True)  # an adaptive target is fast or detailed, chosen by the caller
