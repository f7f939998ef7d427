"""SFT: answer-only labels, a 2-step run changes the weights, an interrupted run resumes from its checkpoint."""

from __future__ import annotations

import pytest
import torch
from transformers import TrainerCallback

from autodrive_p3.answer import MODES, target_text
from autodrive_p3.config import TextWarmupConfig, load_params
from autodrive_p3.data.prompts import prompt_text
from autodrive_p3.policy.model import load_policy
from autodrive_p3.policy.tiny import save_tiny
from autodrive_p3.training.sft import (
    IGNORE,
    P3Collator,
    build_trainer,
    fingerprint,
    resume_point,
    text_example,
    text_warmup,
)
from tests.factories import make_samples


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("sft")
    samples = make_samples(root, "nuscenes", 2) + make_samples(root, "navsim", 2)
    texts = [prompt_text(s, m) + target_text(s, m) for s in samples for m in MODES]
    return root, samples, save_tiny(root / "base", texts, load_params().model.tiny, seed=0)


def trainer_cfg(**over):
    return {**load_params().sft.trainer, "max_steps": 2, "per_device_train_batch_size": 2, **over}


@pytest.mark.parametrize("mode", MODES)
def test_labels_cover_exactly_the_answer_and_end_of_turn(world, mode):
    root, samples, base = world
    _, processor = load_policy(base)
    batch = P3Collator(processor, mode, root)([s.to_row() for s in samples[1:3]])  # mixed nuScenes + NAVSIM
    tok = processor.tokenizer
    for i, s in enumerate(samples[1:3]):
        labels = batch["labels"][i]
        assert tok.decode(labels[labels != IGNORE]) == target_text(s, mode) + "<|im_end|>"
    assert batch["video_grid_thw"].tolist() == [[3, 18, 32], [2, 12, 48]]
    assert (batch["labels"][batch["attention_mask"] == 0] == IGNORE).all()  # padding is never trained


@pytest.mark.parametrize("mode", MODES)
def test_text_example_is_the_conversation_without_its_video(world, mode):
    root, samples, base = world
    _, processor = load_policy(base)
    tok = processor.tokenizer
    for s in samples[1:3]:
        ids, labels = text_example(processor, s, mode)
        assert len(ids) == len(labels)
        assert tok.convert_tokens_to_ids("<|video_pad|>") not in ids
        assert prompt_text(s, mode) in tok.decode(ids)
        assert tok.decode([t for t in labels if t != IGNORE]) == target_text(s, mode) + "<|im_end|>"


def test_text_warmup_lowers_the_answer_loss_deterministically(world):
    root, samples, base = world
    cfg = TextWarmupConfig(steps=12, batch_size=3, learning_rate=3e-3, ego_motion_fraction=0.0)
    runs = []
    for _ in range(2):
        model, processor = load_policy(base)
        before = model.lm_head.weight.detach().clone()
        runs.append(text_warmup(model, processor, samples, cfg, "fast", seed=0))
        assert not torch.equal(before, model.lm_head.weight.detach())
    history = runs[0]
    assert [h["step"] for h in history] == list(range(1, 13))
    assert history[-1]["loss"] < 0.8 * history[0]["loss"]
    assert history[0]["learning_rate"] == 3e-3 and history[-1]["learning_rate"] < 1e-4  # 1-step warm-up, cosine
    assert runs[0] == runs[1]  # same seed, same batches and losses


def test_text_warmup_mixes_fresh_ego_motion_into_each_batch(world, monkeypatch):
    from autodrive_p3.config import CommandRule
    from autodrive_p3.data import ego_motion

    root, samples, base = world
    drawn = []
    real = ego_motion.synthetic_samples

    def counting(*args, **kwargs):
        out = real(*args, **kwargs)
        drawn.extend(s.sample_id for s in out)
        return out

    monkeypatch.setattr(ego_motion, "synthetic_samples", counting)
    cfg = TextWarmupConfig(steps=3, batch_size=4, learning_rate=3e-3, ego_motion_fraction=0.5)
    runs = []
    for _ in range(2):
        model, processor = load_policy(base)
        runs.append(text_warmup(model, processor, samples, cfg, "fast", seed=0, rule=CommandRule(2.0, 1.0)))
    assert len(drawn) == 2 * 3 * 2  # half of every batch of 4, in both runs
    assert runs[0] == runs[1]  # the synthetic stream is seeded too
    with pytest.raises(ValueError, match="command rule"):
        text_warmup(model, processor, samples, cfg, "fast", seed=0)


def test_two_steps_change_the_parameters(world, tmp_path):
    root, samples, base = world
    model, processor = load_policy(base)
    model.train()
    before = {n: p.detach().clone() for n, p in model.named_parameters()}
    trainer = build_trainer(model, processor, samples, trainer_cfg(), tmp_path / "ck", "fast", 0, root)
    trainer.train()
    assert trainer.state.global_step == 2
    changed = [n for n, p in model.named_parameters() if not torch.equal(before[n], p.detach())]
    assert any(n.startswith("lm_head") for n in changed)
    assert any(".visual." in f".{n}" for n in changed)  # gradients reach the vision tower through the answer


class _Crash(TrainerCallback):
    def on_step_begin(self, args, state, control, **kwargs):
        if state.global_step == 1:
            raise KeyboardInterrupt


def test_interrupted_run_resumes_from_last_checkpoint(world, tmp_path):
    root, samples, base = world
    cfg = trainer_cfg(save_steps=1)
    stamp = fingerprint(cfg, samples, base, {"mode": "fast"})
    ckpt = tmp_path / "ck"
    assert resume_point(ckpt, stamp) is None
    model, processor = load_policy(base)
    with pytest.raises(KeyboardInterrupt):
        build_trainer(model, processor, samples, cfg, ckpt, "fast", 0, root, [_Crash()]).train()
    resume = resume_point(ckpt, stamp)
    assert resume is not None and resume.endswith("checkpoint-1")
    model, processor = load_policy(base)
    trainer = build_trainer(model, processor, samples, cfg, ckpt, "fast", 0, root)
    trainer.train(resume_from_checkpoint=resume)
    assert trainer.state.global_step == 2
    # Another fingerprint (changed params or data) never resumes someone else's checkpoint.
    assert resume_point(ckpt, "other") is None and not list(ckpt.glob("checkpoint-*"))
