"""The tiny Qwen2.5-VL: built from params, saved as an HF folder, loaded back like any checkpoint."""

from __future__ import annotations

import json

import pytest
import torch

from autodrive_p3.config import load_params
from autodrive_p3.policy.model import ModelFolderError, check_model_folder, link_model_folder, load_policy
from autodrive_p3.policy.tiny import CHAT_TEMPLATE, SPECIAL_TOKENS, save_tiny, train_tokenizer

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


def test_tokenizer_keeps_its_split_through_save_and_load(tiny_dir):
    # transformers' Qwen2Tokenizer would rebuild Qwen's one-digit split on load and no longer match the merges.
    from autodrive_p3.policy.tiny import train_tokenizer

    built = train_tokenizer(TEXTS, load_params().model.tiny.vocab_size)
    _, processor = load_policy(tiny_dir)
    text = "<answer_planning>[[0.1, 2.3], [0.2, 4.6]]</answer_planning>"
    assert processor.tokenizer(text).input_ids == built(text).input_ids


def test_tokenizer_merges_json_punctuation_and_digit_runs():
    from autodrive_p3.policy.tiny import train_tokenizer

    texts = ['<answer_perception>[{"bbox_2d": [113, 40, 338, 252], "label": "car"}]</answer_perception>'] * 10
    tok = train_tokenizer(texts, vocab_size=400)
    tokens = tok.convert_ids_to_tokens(tok(texts[0]).input_ids)
    assert "113" in tokens and "338" in tokens  # digit runs of up to 3 merge (Qwen's split keeps digits apart)
    assert len(tokens) <= 12, tokens  # tags, keys and punctuation between numbers merge into few tokens
    assert tok.decode(tok(texts[0]).input_ids) == texts[0]


def test_tokenizer_training_is_deterministic():
    from autodrive_p3.policy.tiny import train_tokenizer

    a, b = (train_tokenizer(TEXTS * 2, vocab_size=500) for _ in range(2))
    assert a.get_vocab() == b.get_vocab()


@pytest.mark.parametrize(
    ("digits", "tokens"),
    [
        (3, ["-", "22", ".", "01"]),  # runs of up to 3 digits: the default
        (1, ["-", "2", "2", ".", "0", "1"]),  # one digit per token, as Qwen2's own pre-tokenizer
    ],
)
def test_digits_per_token_sets_how_numbers_split(digits, tokens):
    tok = train_tokenizer(["-22.01 -13.5 7.25"] * 4, vocab_size=400, min_frequency=1, digits_per_token=digits)
    assert tok.convert_ids_to_tokens(tok("-22.01").input_ids) == tokens
