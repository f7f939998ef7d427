"""SFT: answer-only labels, a 2-step run changes the weights, an interrupted run resumes from its checkpoint."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from transformers import TrainerCallback

from autodrive_p3.answer import MODES, target_text
from autodrive_p3.config import TextWarmupConfig, load_params
from autodrive_p3.data.prompts import prompt_text
from autodrive_p3.policy.model import load_policy
from autodrive_p3.policy.tiny import save_tiny
from autodrive_p3.training.resume import fingerprint, resume_point
from autodrive_p3.training.sft import (
    IGNORE,
    P3Collator,
    build_trainer,
    drops_history,
    text_example,
    text_warmup,
    with_history_dropout,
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


def test_history_dropout_empties_a_seeded_share_of_the_histories():
    ids = [f"sample-{i}" for i in range(4000)]
    dropped = {i for i in ids if drops_history(i, 0.1, seed=0)}
    assert 0.09 < len(dropped) / len(ids) < 0.11
    assert dropped == {i for i in ids if drops_history(i, 0.1, seed=0)}  # the same on every pass and resume
    assert dropped != {i for i in ids if drops_history(i, 0.1, seed=1)}  # the seed draws another share
    assert not any(drops_history(i, 0.0, seed=0) for i in ids)  # 0 = the paper's prompts


def test_a_dropped_sample_keeps_everything_but_its_history(world):
    root, samples, base = world
    _, processor = load_policy(base)
    out = with_history_dropout(samples, 0.5, seed=0)
    dropped = [drops_history(s.sample_id, 0.5, seed=0) for s in samples]
    assert any(dropped) and not all(dropped)  # the fixture's ids give both kinds
    for s, o, d in zip(samples, out, dropped, strict=True):
        assert o.history == (() if d else s.history)
        assert dataclasses.replace(o, history=s.history) == s
        if d:  # the prompt the no_history ablation trains and is evaluated on
            assert "historical trajectory of the ego vehicle is []." in processor.tokenizer.decode(
                text_example(processor, o, "fast")[0]
            )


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


class _Stop(Exception):
    pass


@pytest.mark.parametrize("mix", [0.0, 0.5])  # with synthetic ego motion, the stream resumes where it stopped
def test_text_warmup_killed_and_resumed_is_bit_identical(world, tmp_path, mix):
    from autodrive_p3.config import CommandRule

    root, samples, base = world
    cfg = TextWarmupConfig(steps=5, batch_size=4, learning_rate=3e-3, ego_motion_fraction=mix)
    rule = CommandRule(2.0, 1.0)
    model, processor = load_policy(base)
    full = text_warmup(model, processor, samples, cfg, "fast", seed=0, rule=rule)
    expected = {n: p.detach().clone() for n, p in model.named_parameters()}

    def die_at_3(step, row):
        if step == 3:
            raise _Stop

    model, processor = load_policy(base)
    with pytest.raises(_Stop):  # killed at step 3; the checkpoint of step 2 survives
        text_warmup(
            model,
            processor,
            samples,
            cfg,
            "fast",
            seed=0,
            on_step=die_at_3,
            ckpt_dir=tmp_path,
            save_steps=2,
            rule=rule,
        )
    assert sorted(p.name for p in tmp_path.glob("warmup-*")) == ["warmup-2"]
    model, processor = load_policy(base)
    resumed = text_warmup(model, processor, samples, cfg, "fast", seed=0, ckpt_dir=tmp_path, save_steps=2, rule=rule)
    assert resumed == full  # the whole history, the resumed steps included
    assert all(torch.equal(expected[n], p.detach()) for n, p in model.named_parameters())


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
    cfg = trainer_cfg(save_steps=1, warmup_steps=0)  # a step-1 learning rate of 0 would hide a lost update
    model, processor = load_policy(base)
    build_trainer(model, processor, samples, cfg, tmp_path / "full", "fast", 0, root).train()
    uninterrupted = {n: p.detach().clone() for n, p in model.named_parameters()}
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
    # The checkpoint's weights were loaded (the legacy key names used to leave all but lm_head untrained): the
    # resumed run ends bit-identical to the uninterrupted one on CPU.
    assert all(torch.equal(uninterrupted[n], p.detach()) for n, p in model.named_parameters())
    # Another fingerprint (changed params or data) never resumes someone else's checkpoint.
    assert resume_point(ckpt, "other") is None and not list(ckpt.glob("checkpoint-*"))


def test_a_half_written_checkpoint_is_not_resumed(tmp_path):
    ckpt = tmp_path / "ck"
    assert resume_point(ckpt, "fp") is None
    whole, partial = ckpt / "checkpoint-2", ckpt / "checkpoint-3"
    whole.mkdir()
    (whole / "model.safetensors").write_text("x")
    (whole / "trainer_state.json").write_text("{}")
    partial.mkdir()
    (partial / "model.safetensors").write_text("x")  # killed before optimizer / RNG / trainer_state were written
    assert resume_point(ckpt, "fp") == str(whole)
    assert not partial.exists()


def test_a_run_resumed_at_max_steps_trains_no_further_step(world, tmp_path):
    from autodrive_p3.training.resume import train_or_restore

    root, samples, base = world
    cfg = trainer_cfg(max_steps=1, save_steps=1, warmup_steps=0)  # 4 samples, batch 2: an epoch outlasts max_steps
    model, processor = load_policy(base)
    build_trainer(model, processor, samples, cfg, tmp_path / "ck", "fast", 0, root).train()
    done = {n: p.detach().clone() for n, p in model.named_parameters()}
    model, processor = load_policy(base)
    trainer = build_trainer(model, processor, samples, cfg, tmp_path / "ck", "fast", 0, root)
    train_or_restore(trainer, str(tmp_path / "ck" / "checkpoint-1"))
    assert trainer.state.global_step == 1  # the Trainer's loop alone ran step 2
    assert all(torch.equal(done[n], p.detach()) for n, p in model.named_parameters())
