"""The tiny Qwen2.5-VL: built from params, saved as an HF folder, loaded back like any checkpoint."""

from __future__ import annotations

import json

import pytest
import torch

from autodrive_p3.config import load_params
from autodrive_p3.policy.model import ModelFolderError, check_model_folder, link_model_folder, load_policy
from autodrive_p3.policy.tiny import CHAT_TEMPLATE, SPECIAL_TOKENS, save_tiny

TEXTS = ["You are an expert driving assistant. <answer_planning>[[0.1, 2.3], [0.2, 4.6]]</answer_planning>"] * 20


@pytest.fixture(scope="module")
def tiny_dir(tmp_path_factory):
    cfg = load_params().model.tiny
    return save_tiny(tmp_path_factory.mktemp("base"), TEXTS, cfg, seed=0)


def test_folder_is_safetensors_and_passes_the_check(tiny_dir):
    assert (tiny_dir / "model.safetensors").is_file()
    assert not list(tiny_dir.glob("*.bin"))
    info = check_model_folder(tiny_dir)
    assert info["num_hidden_layers"] == load_params().model.tiny.num_hidden_layers


def test_round_trip_gives_the_same_logits(tiny_dir):
    from autodrive_p3.policy.tiny import build_tiny

    built, _ = build_tiny(TEXTS, load_params().model.tiny, seed=0)
    loaded, processor = load_policy(tiny_dir)
    ids = processor.tokenizer("<|im_start|>user\n<answer_planning>[[0.1, 2.3]]", return_tensors="pt").input_ids
    with torch.no_grad():
        a = built.eval()(input_ids=ids).logits
        b = loaded(input_ids=ids).logits
    assert torch.allclose(a, b)
    assert type(loaded).__name__ == "Qwen2_5_VLForConditionalGeneration"
    assert type(processor).__name__ == "Qwen2_5_VLProcessor"


def test_seed_decides_the_weights(tiny_dir):
    from autodrive_p3.policy.tiny import build_tiny

    a, _ = build_tiny(TEXTS, load_params().model.tiny, seed=0)
    b, _ = build_tiny(TEXTS, load_params().model.tiny, seed=1)
    assert not torch.equal(a.lm_head.weight, b.lm_head.weight)


def test_special_tokens_are_single_tokens_and_ids_match_the_config(tiny_dir):
    _, processor = load_policy(tiny_dir)
    tok = processor.tokenizer
    for t in SPECIAL_TOKENS:
        assert len(tok(t).input_ids) == 1, t
    cfg = json.loads((tiny_dir / "config.json").read_text())
    assert cfg["video_token_id"] == tok.convert_tokens_to_ids("<|video_pad|>")
    assert cfg["vision_start_token_id"] == tok.convert_tokens_to_ids("<|vision_start|>")
    assert tok.eos_token == "<|im_end|>"


def test_chat_template_dispatches_on_type_not_on_keys(tiny_dir):
    _, processor = load_policy(tiny_dir)
    # HF datasets give each part every key: the text part carries video=None, the video part text=None.
    messages = [
        {"role": "user", "content": [{"type": "video", "text": None}, {"type": "text", "text": "go", "video": None}]},
        {"role": "assistant", "content": [{"type": "text", "text": "ok", "video": None}]},
    ]
    text = processor.apply_chat_template(messages, tokenize=False, chat_template=CHAT_TEMPLATE)
    assert text == (
        "<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n"
        "<|im_start|>user\n<|vision_start|><|video_pad|><|vision_end|>go<|im_end|>\n"
        "<|im_start|>assistant\nok<|im_end|>\n"
    )
    assert text.count("<|video_pad|>") == 1


def test_processor_keeps_stored_frame_sizes(tiny_dir):
    _, processor = load_policy(tiny_dir)
    assert processor.video_processor.size.shortest_edge == processor.video_processor.size.longest_edge == 112896


def test_check_names_the_missing_piece(tmp_path, tiny_dir):
    with pytest.raises(ModelFolderError, match="config.json: not found"):
        check_model_folder(tmp_path)
    linked = link_model_folder(tiny_dir, tmp_path / "linked")
    assert check_model_folder(linked) == check_model_folder(tiny_dir)
    (linked / "model.safetensors").unlink()
    with pytest.raises(ModelFolderError, match="no \\*.safetensors"):
        check_model_folder(linked)
