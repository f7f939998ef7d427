"""SFT: answer-only labels, a 2-step run changes the weights, an interrupted run resumes from its checkpoint."""

from __future__ import annotations

import pytest
import torch
from transformers import TrainerCallback

from autodrive_p3.config import load_params
from autodrive_p3.data.prompts import MODES, prompt_text, target_text
from autodrive_p3.policy.model import load_policy
from autodrive_p3.policy.tiny import save_tiny
from autodrive_p3.training.sft import IGNORE, P3Collator, build_trainer, fingerprint, resume_point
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
