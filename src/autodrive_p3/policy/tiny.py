"""A tiny, randomly initialised Qwen2.5-VL built locally: the embedded default's base model.

Everything is the real thing at toy size: a :class:`~transformers.Qwen2_5_VLConfig` whose sizes come from
``params.yaml: model.tiny``, a byte-level BPE tokenizer trained with ``tokenizers`` on the training prompts and
answers (Qwen's special tokens and chat format, a pre-tokenizer of its own, below), and the real Qwen2.5-VL image /
video processors.
The result is saved as an ordinary Hugging Face folder (safetensors) that ``AutoProcessor`` and
``AutoModelForImageTextToText`` load like any checkpoint, so every later stage runs the code path it would run on
Qwen2.5-VL-3B-Instruct.

The chat template renders Qwen's format (``<|im_start|>role\\n...<|im_end|>\\n``, a vision part as
``<|vision_start|><|video_pad|><|vision_end|>``). Unlike Qwen's stock template it dispatches on ``part['type']``:
HF datasets give every content part every key (``{"type": "text", "text": .., "video": None}``), so a
``'video' in part`` test would turn every text part into a video. The assistant turn is wrapped in
``{% generation %}`` so ``return_assistant_tokens_mask`` works.

Example:
    >>> tok = train_tokenizer(["<think_planning> go straight </think_planning> [[0.0, 1.5]]"] * 4, vocab_size=300)
    >>> tok.convert_ids_to_tokens(tok("<|im_start|>user").input_ids)[0]
    '<|im_start|>'
    >>> tok.decode(tok("[[0.0, 1.5]]").input_ids)
    '[[0.0, 1.5]]'
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import torch
from tokenizers import Regex, Tokenizer, decoders, normalizers, pre_tokenizers, trainers
from tokenizers.models import BPE
from transformers import (
    PreTrainedTokenizerFast,
    Qwen2_5_VLConfig,
    Qwen2_5_VLForConditionalGeneration,
    Qwen2_5_VLProcessor,
    Qwen2VLImageProcessor,
    Qwen2VLVideoProcessor,
)

from autodrive_p3.config import TinyModelConfig

# Qwen2.5-VL's special tokens, in Qwen's order (ids differ: ours start at 0).
SPECIAL_TOKENS = (
    "<|endoftext|>",
    "<|im_start|>",
    "<|im_end|>",
    "<|object_ref_start|>",
    "<|object_ref_end|>",
    "<|box_start|>",
    "<|box_end|>",
    "<|quad_start|>",
    "<|quad_end|>",
    "<|vision_start|>",
    "<|vision_end|>",
    "<|vision_pad|>",
    "<|image_pad|>",
    "<|video_pad|>",
)

# Pre-tokenizer split: runs of up to 3 digits, every other run up to a digit or a line break, line breaks.
# Qwen2's own split (one digit at a time, words, punctuation and spaces apart) lets BPE merge nothing across the
# answers' JSON punctuation and nothing inside a number: on the embedded default it stopped at 551 tokens with
# fast-mode answers of 102-290 (nuScenes) / 239-376 (NAVSIM) tokens. With this split, '], "label": "' or
# '<answer_planning>[[' become single tokens and numbers are 3-digit chunks (as in GPT-4's and Llama 3's
# pre-tokenizers): answers are about half as long (docs/policy-sft-evaluate.md). Line breaks stay apart so an
# answer tokenizes the same alone as after "<|im_start|>assistant\n" (the SFT collator checks it).
# The folder's tokenizer is a plain fast tokenizer (tokenizer.json as trained): transformers 5's Qwen2Tokenizer
# rebuilds Qwen's own split from vocab + merges when it loads, which would not match the merges learnt here.
# ``model.tiny.digits_per_token`` sets the run length: 3 (the default: answers about half as long) or 1 (Qwen2's own
# one digit per token, which lets digit-wise arithmetic compose; docs/demo.md measures both).
_SPLIT = r"\p{{N}}{{1,{digits}}}|[^\p{{N}}\r\n]+|[\r\n]+"

DEFAULT_SYSTEM = "You are a helpful assistant."

CHAT_TEMPLATE = (
    "{%- for message in messages -%}\n"
    "{%- if loop.first and message['role'] != 'system' -%}\n"
    "{{- '<|im_start|>system\\n" + DEFAULT_SYSTEM + "<|im_end|>\\n' -}}\n"
    "{%- endif -%}\n"
    "{{- '<|im_start|>' + message['role'] + '\\n' -}}\n"
    "{%- if message['role'] == 'assistant' -%}{%- generation -%}\n"
    "{%- if message['content'] is string -%}{{- message['content'] -}}\n"
    "{%- else -%}{%- for part in message['content'] -%}"
    "{%- if part['type'] == 'text' -%}{{- part['text'] -}}{%- endif -%}"
    "{%- endfor -%}{%- endif -%}\n"
    "{{- '<|im_end|>' -}}{%- endgeneration -%}{{- '\\n' -}}\n"
    "{%- else -%}\n"
    "{%- if message['content'] is string -%}{{- message['content'] -}}\n"
    "{%- else -%}{%- for part in message['content'] -%}\n"
    "{%- if part['type'] == 'image' -%}{{- '<|vision_start|><|image_pad|><|vision_end|>' -}}\n"
    "{%- elif part['type'] == 'video' -%}{{- '<|vision_start|><|video_pad|><|vision_end|>' -}}\n"
    "{%- elif part['type'] == 'text' -%}{{- part['text'] -}}\n"
    "{%- endif -%}\n"
    "{%- endfor -%}{%- endif -%}\n"
    "{{- '<|im_end|>\\n' -}}\n"
    "{%- endif -%}\n"
    "{%- endfor -%}\n"
    "{%- if add_generation_prompt -%}{{- '<|im_start|>assistant\\n' -}}{%- endif -%}\n"
)


def train_tokenizer(
    texts: Iterable[str], vocab_size: int, min_frequency: int = 2, digits_per_token: int = 3
) -> PreTrainedTokenizerFast:
    """Byte-level BPE trained on ``texts`` with Qwen's special tokens; eos = ``<|im_end|>``, pad = ``<|endoftext|>``.

    ``vocab_size`` is an upper bound: a small corpus yields fewer merges; a pair seen fewer than ``min_frequency``
    times is never merged (no tokens for one-off numbers). Every byte is in the base alphabet, so any text
    round-trips. Training is deterministic for the same texts.
    """
    tok = Tokenizer(BPE())
    tok.normalizer = normalizers.NFC()
    tok.pre_tokenizer = pre_tokenizers.Sequence(
        [
            pre_tokenizers.Split(Regex(_SPLIT.format(digits=digits_per_token)), behavior="isolated"),
            pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=False),
        ]
    )
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size,
        min_frequency=min_frequency,
        special_tokens=list(SPECIAL_TOKENS),
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    tok.train_from_iterator(texts, trainer)
    hf = PreTrainedTokenizerFast(
        tokenizer_object=tok, eos_token="<|im_end|>", pad_token="<|endoftext|>", model_max_length=32768
    )
    hf.chat_template = CHAT_TEMPLATE
    return hf


def build_processor(tokenizer: PreTrainedTokenizerFast, frame_pixels: int) -> Qwen2_5_VLProcessor:
    """The real Qwen2.5-VL processor around ``tokenizer``; frames of exactly ``frame_pixels`` px are kept as is.

    ``cap_pixels_per_frame=False`` keeps transformers' per-frame behaviour (and silences its deprecation warning):
    our clips are 4-6 frames, far below the total-video budget that cap would apply.
    """
    size = {"shortest_edge": frame_pixels, "longest_edge": frame_pixels}
    return Qwen2_5_VLProcessor(
        image_processor=Qwen2VLImageProcessor(size=size),
        tokenizer=tokenizer,
        video_processor=Qwen2VLVideoProcessor(size=size, cap_pixels_per_frame=False),
        chat_template=CHAT_TEMPLATE,
    )


def tiny_config(cfg: TinyModelConfig, tokenizer: PreTrainedTokenizerFast) -> Qwen2_5_VLConfig:
    """A Qwen2.5-VL config with ``cfg``'s sizes and ``tokenizer``'s vocabulary and special token ids."""
    ids = tokenizer.convert_tokens_to_ids
    head_dim = cfg.hidden_size // cfg.num_attention_heads
    # M-RoPE splits the rotary half-dimension into (temporal, height, width) sections, Qwen's 16:24:24 ratio.
    half = head_dim // 2
    t = half // 4
    mrope = [t, (half - t) // 2, half - t - (half - t) // 2]
    return Qwen2_5_VLConfig(
        text_config={
            "vocab_size": len(tokenizer),
            "hidden_size": cfg.hidden_size,
            "intermediate_size": cfg.intermediate_size,
            "num_hidden_layers": cfg.num_hidden_layers,
            "num_attention_heads": cfg.num_attention_heads,
            "num_key_value_heads": cfg.num_key_value_heads,
            "max_position_embeddings": cfg.max_position_embeddings,
            "rope_parameters": {"rope_type": "default", "rope_theta": 1_000_000.0, "mrope_section": mrope},
            "bos_token_id": None,
            "eos_token_id": tokenizer.eos_token_id,
            "pad_token_id": tokenizer.pad_token_id,
        },
        vision_config={
            "depth": cfg.vision_depth,
            "hidden_size": cfg.vision_hidden_size,
            "intermediate_size": cfg.vision_intermediate_size,
            "num_heads": cfg.vision_num_heads,
            "out_hidden_size": cfg.hidden_size,
            # The last block attends globally, the others within windows (Qwen2.5-VL: every 8th block is global).
            "fullatt_block_indexes": [cfg.vision_depth - 1],
            "window_size": 112,
            "tokens_per_second": 2,
        },
        image_token_id=ids("<|image_pad|>"),
        video_token_id=ids("<|video_pad|>"),
        vision_start_token_id=ids("<|vision_start|>"),
        vision_end_token_id=ids("<|vision_end|>"),
        tie_word_embeddings=False,
    )


def build_tiny(
    texts: Iterable[str], cfg: TinyModelConfig, seed: int
) -> tuple[Qwen2_5_VLForConditionalGeneration, Qwen2_5_VLProcessor]:
    """Tokenizer trained on ``texts``, processor, and a randomly initialised model (``torch.manual_seed(seed)``)."""
    tokenizer = train_tokenizer(texts, cfg.vocab_size, cfg.bpe_min_frequency, cfg.digits_per_token)
    processor = build_processor(tokenizer, cfg.frame_pixels)
    torch.manual_seed(seed)
    model = Qwen2_5_VLForConditionalGeneration(tiny_config(cfg, tokenizer))
    gen = model.generation_config
    gen.eos_token_id = [tokenizer.eos_token_id, tokenizer.pad_token_id]
    gen.pad_token_id = tokenizer.pad_token_id
    gen.bos_token_id = None
    gen.do_sample = False
    return model, processor


def save_tiny(out_dir: str | Path, texts: Iterable[str], cfg: TinyModelConfig, seed: int) -> Path:
    """Build the tiny model and save it as an HF folder (safetensors weights, processor, chat template)."""
    out = Path(out_dir)
    model, processor = build_tiny(texts, cfg, seed)
    out.mkdir(parents=True, exist_ok=True)
    model.save_pretrained(out, safe_serialization=True)
    processor.save_pretrained(out)
    return out
