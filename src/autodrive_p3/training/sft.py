"""Cold-start SFT on P3 samples with TRL's ``SFTTrainer``: the loss on the assistant answer only.

Batches are built by :class:`P3Collator` rather than TRL's vision collator, which handles images but not video
clips: each sample is encoded on its own (its own frame size and 2-fps metadata, :func:`prompts.encode`), then the
batch is right-padded. Labels are -100 everywhere except the assistant answer and its closing ``<|im_end|>``
(the end-of-turn token the model must learn to emit), so the prompt and the 432 / 288 visual tokens never enter the
loss. TRL still owns the optimiser, schedule, logging and checkpoints (``params.yaml: sft.trainer`` is
``trl.SFTConfig`` verbatim), and ``accelerate launch`` + a DeepSpeed config scale the same code to 8 GPUs.

Text warm-up (``sft.text_warmup``, embedded default only): a randomly initialised tiny model has to learn the
answer grammar (six tags, JSON boxes, 2- or 3-vectors) from ~140 samples, which SFT alone did not teach it within
minutes; a pretrained Qwen2.5-VL-3B already writes JSON. :func:`text_warmup` first trains the model as a plain
language model on the same train samples with the video left out (the prompt text, loss on the answer only), a
step at a fraction of an SFT step's cost; SFT then starts from a model that writes the format.

Resuming (``training.resume``): checkpoints go to ``<models_dir>/sft-checkpoints`` with a fingerprint of what was
trained (the params, the training sample ids, the base model's config); a rerun with the same fingerprint continues
from the last checkpoint with its weights loaded strictly, a changed one starts afresh. The warm-up checkpoints
itself too (``warmup-<step>/`` beside the trainer's ``checkpoint-<step>/``: weights, AdamW state, both RNG states,
the batch order and the loss history), so a run killed during the warm-up resumes it bit-identically.

History dropout (``sft.history_dropout``): a share of the train samples is shown with an empty history trajectory,
the prompt GRPO's no_history ablation trains and is evaluated on. Without it that ablation starts from an SFT model
that never saw such a prompt, and the tiny model's answers to it did not parse (99-100 %, docs/demo.md). Which
samples lose their history is a seeded hash of the sample id: the same ones in the warm-up's every pass and in SFT,
on every rank and across resumes.
"""

from __future__ import annotations

import hashlib
import json
import math
import random
import shutil
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_model, save_model
from transformers import TrainerCallback
from trl import SFTTrainer

from autodrive_p3.answer import Mode, target_text
from autodrive_p3.data.prompts import encode, encode_clips, load_frames, messages
from autodrive_p3.training.resume import ExactResumeMixin
from autodrive_p3.training.settings import process_group_settings
from autodrive_p3.types import Sample

IGNORE = -100


def answer_labels(tokenizer, ids: list[int], sample: Sample, mode: Mode, target: str | None = None) -> list[int]:
    """Labels of a whole conversation's token ``ids``: the answer and its ``<|im_end|>``, IGNORE elsewhere.

    The answer is ``target`` when given (a distillation target: a teacher's answer), else the sample's own
    :func:`answer.target_text`. The conversation must end with exactly the answer as it tokenizes on its own, then
    the template's final line break (not trained); anything else is an error naming the sample.
    """
    text = target_text(sample, mode) if target is None else target
    answer = tokenizer(text + tokenizer.eos_token, add_special_tokens=False).input_ids
    tail = tokenizer("\n", add_special_tokens=False).input_ids  # after the final <|im_end|>
    start = len(ids) - len(answer) - len(tail)
    if ids[start : start + len(answer)] != answer or ids[len(ids) - len(tail) :] != tail:
        raise ValueError(f"{sample.sample_id}: the answer does not tokenize the same inside the conversation")
    labels = [IGNORE] * len(ids)
    labels[start : start + len(answer)] = answer
    return labels


class P3Collator:
    """Sample rows -> model inputs with answer-only labels. ``root``: where the frame paths are relative to.

    A row with a ``target`` column (:func:`build_trainer`'s ``targets``) trains on that answer text instead of the
    sample's labels: the distillation stage's kept teacher answers go through this same path.
    """

    def __init__(self, processor, mode: Mode, root: str | Path = ".") -> None:
        self.processor = processor
        self.mode = mode
        self.root = root
        self.pad_id = processor.tokenizer.pad_token_id

    def encode_one(self, sample: Sample, target: str | None = None) -> dict[str, torch.Tensor]:
        if target is None:
            batch = encode(self.processor, [sample], self.mode, self.root, with_answer=True)
        else:
            conv = [*messages(sample, self.mode), {"role": "assistant", "content": [{"type": "text", "text": target}]}]
            batch = encode_clips(self.processor, [conv], [load_frames(sample, self.root)], generation=False)
        ids = batch["input_ids"][0].tolist()
        labels = answer_labels(self.processor.tokenizer, ids, sample, self.mode, target)
        return {**{k: v for k, v in batch.items()}, "labels": torch.tensor([labels])}

    def __call__(self, rows: list[dict[str, Any]]) -> dict[str, torch.Tensor]:
        parts = []
        for r in rows:
            if isinstance(r, Sample):
                parts.append(self.encode_one(r))
            else:
                row = dict(r)
                target = row.pop("target", None)
                parts.append(self.encode_one(Sample.from_row(row), target))
        width = max(p["input_ids"].shape[1] for p in parts)

        def pad(key: str, value: int) -> torch.Tensor:
            return torch.cat(
                [torch.nn.functional.pad(p[key], (0, width - p[key].shape[1]), value=value) for p in parts]
            )

        out = {
            "input_ids": pad("input_ids", self.pad_id),
            "attention_mask": pad("attention_mask", 0),
            "labels": pad("labels", IGNORE),
            "pixel_values_videos": torch.cat([p["pixel_values_videos"] for p in parts]),
            "video_grid_thw": torch.cat([p["video_grid_thw"] for p in parts]),
            "second_per_grid_ts": torch.cat([torch.as_tensor(p["second_per_grid_ts"]) for p in parts]),
        }
        if "mm_token_type_ids" in parts[0]:
            out["mm_token_type_ids"] = pad("mm_token_type_ids", 0)
        return out


def drops_history(sample_id: str, fraction: float, seed: int) -> bool:
    """Whether sample ``sample_id`` trains without its history: a seeded hash of the id below ``fraction``.

    >>> drops_history("93b135d0", 0.0, 0), drops_history("93b135d0", 0.999, 0)
    (False, True)
    """
    if fraction <= 0.0:
        return False
    digest = hashlib.sha256(f"{seed}:{sample_id}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0**64 < fraction


def with_history_dropout(samples: list[Sample], fraction: float, seed: int) -> list[Sample]:
    """``samples`` with the history emptied where :func:`drops_history` says so (the order and ids unchanged)."""
    return [s.without_history() if drops_history(s.sample_id, fraction, seed) else s for s in samples]


def text_example(processor, sample: Sample, mode: Mode) -> tuple[list[int], list[int]]:
    """Token ids and labels of ``sample``'s conversation without its video part; labels on the answer only."""
    conv = messages(sample, mode, with_answer=True)
    conv[0]["content"] = [p for p in conv[0]["content"] if p["type"] == "text"]
    tok = processor.tokenizer
    ids = tok(processor.apply_chat_template(conv, tokenize=False), add_special_tokens=False).input_ids
    return ids, answer_labels(tok, ids, sample, mode)


def _save_warmup(
    ckpt_dir: Path, step: int, model, opt, rng: random.Random, order: list, history: list, synthetic_rng=None
) -> None:
    """``ckpt_dir/warmup-<step>/`` written whole (tmp + rename), then the older warm-up checkpoints removed."""
    final = ckpt_dir / f"warmup-{step}"
    tmp = ckpt_dir / f".warmup-{step}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    save_model(model, str(tmp / "model.safetensors"))  # handles tied weights
    torch.save({"optimizer": opt.state_dict(), "torch_rng": torch.get_rng_state()}, tmp / "optimizer.pt")
    state = {"step": step, "python_rng": rng.getstate(), "order": order, "history": history}
    if synthetic_rng is not None:  # the ego-motion stream's generator: a resume draws the motions it would have
        state["synthetic_rng"] = synthetic_rng.bit_generator.state
    (tmp / "state.json").write_text(json.dumps(state))
    shutil.rmtree(final, ignore_errors=True)
    tmp.rename(final)
    for old in ckpt_dir.glob("warmup-*"):
        if old != final:
            shutil.rmtree(old, ignore_errors=True)


def last_warmup(ckpt_dir: Path | None) -> Path | None:
    """The newest ``warmup-<step>`` folder in ``ckpt_dir``, or None."""
    found = sorted(ckpt_dir.glob("warmup-*"), key=lambda p: int(p.name.split("-")[1])) if ckpt_dir else []
    return found[-1] if found else None


def last_warmup_history(ckpt_dir: Path) -> list[dict]:
    """The per-step history saved with the newest warm-up checkpoint ([] without one)."""
    found = last_warmup(ckpt_dir)
    return json.loads((found / "state.json").read_text())["history"] if found else []


def text_warmup(
    model,
    processor,
    samples: list[Sample],
    cfg,
    mode: Mode,
    seed: int,
    on_step=None,
    ckpt_dir: Path | None = None,
    save_steps: int = 0,
    rule=None,
) -> list[dict]:
    """``cfg.steps`` AdamW steps of text-only language modelling on ``samples`` (see the module docstring).

    Batches of ``cfg.batch_size`` are drawn epoch by epoch from a seeded shuffle; with ``cfg.ego_motion_fraction``
    > 0 that share of every batch is fresh synthetic ego motion (:mod:`autodrive_p3.data.ego_motion`, commands by
    ``rule``, sources in the proportion of ``samples``), never repeated. The learning rate warms up linearly over
    the first 5 % of the steps, then decays to 0 on a cosine. ``on_step(step, row)`` gets every step's
    ``{"loss", "learning_rate"}``. With ``ckpt_dir`` and ``save_steps`` > 0 the state is saved every ``save_steps``
    steps and at the end, and a ``warmup-<step>`` folder found there is resumed (bit-identically on CPU).
    Returns the per-step history (resumed steps included).
    """
    examples = [text_example(processor, s, mode) for s in samples]
    n_synthetic = int(round(cfg.batch_size * cfg.ego_motion_fraction))
    synthetic_rng = synthetic = None
    if n_synthetic:
        import numpy as np

        synthetic_rng = np.random.default_rng(seed + 7919)  # a stream of its own: the shuffle above is unchanged
        synthetic = _ego_motion_stream(processor, samples, mode, synthetic_rng, rule)
    pad = processor.tokenizer.pad_token_id
    device = next(model.parameters()).device
    torch.manual_seed(seed)
    rng = random.Random(seed)
    warm = max(1, cfg.steps // 20)

    def lr_at(step: int) -> float:
        if step < warm:
            return cfg.learning_rate * (step + 1) / warm
        return cfg.learning_rate * 0.5 * (1 + math.cos(math.pi * (step - warm) / max(1, cfg.steps - warm)))

    opt = torch.optim.AdamW(model.parameters(), lr=cfg.learning_rate, weight_decay=0.0)
    model.train()
    order: list[int] = []
    history: list[dict] = []
    start = 0
    found = last_warmup(ckpt_dir)
    if found is not None:
        state = json.loads((found / "state.json").read_text())
        load_model(model, str(found / "model.safetensors"), device=str(device))
        extra = torch.load(found / "optimizer.pt", weights_only=True)
        opt.load_state_dict(extra["optimizer"])
        torch.set_rng_state(extra["torch_rng"])
        version, internal, gauss = state["python_rng"]
        rng.setstate((version, tuple(internal), gauss))
        start, order, history = state["step"], state["order"], state["history"]
        if synthetic_rng is not None:
            synthetic_rng.bit_generator.state = state["synthetic_rng"]
    for step in range(start, cfg.steps):
        take = cfg.batch_size - n_synthetic
        while len(order) < take:  # the next epoch's shuffle follows the rest of this one
            order += rng.sample(range(len(examples)), len(examples))
        batch, order = [examples[i] for i in order[:take]], order[take:]
        if synthetic is not None:
            batch += [next(synthetic) for _ in range(n_synthetic)]
        width = max(len(ids) for ids, _ in batch)
        ids = torch.tensor([a + [pad] * (width - len(a)) for a, _ in batch], device=device)
        labels = torch.tensor([b + [IGNORE] * (width - len(b)) for _, b in batch], device=device)
        mask = torch.tensor([[1] * len(a) + [0] * (width - len(a)) for a, _ in batch], device=device)
        for group in opt.param_groups:
            group["lr"] = lr_at(step)
        loss = model(input_ids=ids, attention_mask=mask, labels=labels).loss
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        opt.zero_grad(set_to_none=True)
        row = {"loss": float(loss.detach()), "learning_rate": lr_at(step)}
        history.append({"step": step + 1, **row})
        if ckpt_dir is not None and save_steps > 0 and ((step + 1) % save_steps == 0 or step + 1 == cfg.steps):
            _save_warmup(ckpt_dir, step + 1, model, opt, rng, order, history, synthetic_rng)
        if on_step is not None:
            on_step(step + 1, row)
    return history


def _ego_motion_stream(processor, samples: list[Sample], mode: Mode, rng, rule):
    """Endless text examples of synthetic ego motion drawn with the numpy generator ``rng``, each source as often as
    in ``samples``; nothing is drawn ahead, so ``rng``'s state after k examples is the stream's resume point."""
    import numpy as np

    from autodrive_p3.data.ego_motion import synthetic_samples

    if rule is None:
        raise ValueError("text_warmup: ego_motion_fraction > 0 needs the data build's command rule")
    sources = sorted({s.source for s in samples})
    weights = np.array([sum(s.source == src for s in samples) for src in sources], dtype=float)
    while True:
        src = sources[int(rng.choice(len(sources), p=weights / weights.sum()))]
        yield text_example(processor, synthetic_samples(1, src, rng, rule)[0], mode)


class TrackerCallback(TrainerCallback):
    """Forward the trainer's logs (loss, learning_rate, grad_norm, ...) to a Tracker as per-step curves."""

    def __init__(self, tracker) -> None:
        self.tracker = tracker
        self.history: list[dict[str, float]] = []

    def on_log(self, args, state, control, logs=None, **kwargs):
        scalars = {k: float(v) for k, v in (logs or {}).items() if isinstance(v, int | float)}
        if scalars and state.is_world_process_zero:
            self.history.append({"step": state.global_step, **scalars})
            self.tracker.log_metrics(scalars, step=state.global_step)


class P3SFTTrainer(ExactResumeMixin, SFTTrainer):
    """``trl.SFTTrainer`` whose resume loads the checkpoint's weights strictly (``training.resume``)."""


def sft_args(trainer_cfg: dict[str, Any], output_dir: str | Path, seed: int):
    """``trl.SFTConfig`` from ``sft.trainer`` plus the settings the stage fixes (TRL's own checks run here)."""
    from trl import SFTConfig

    return SFTConfig(
        output_dir=str(output_dir),
        seed=seed,
        remove_unused_columns=False,  # the collator needs the raw sample columns
        dataset_kwargs={"skip_prepare_dataset": True},  # batches are built on the fly from frames
        report_to=[],  # curves go to our tracker (TrackerCallback), one MLflow run per stage
        **{**process_group_settings(), **trainer_cfg},  # a CUDA-less multi-process launch: gloo
    )


def build_trainer(
    model,
    processor,
    samples: list[Sample],
    trainer_cfg: dict[str, Any],
    output_dir: str | Path,
    mode: Mode,
    seed: int,
    root: str | Path = ".",
    callbacks: list | None = None,
    targets: list[str] | None = None,
):
    """An ``SFTTrainer`` over ``samples`` with :class:`P3Collator`; ``trainer_cfg`` fills ``trl.SFTConfig``.

    ``targets`` (one per sample): the answer texts to train on instead of the samples' labels (distillation).
    """
    from datasets import Dataset

    args = sft_args(trainer_cfg, output_dir, seed)
    rows = [s.to_row() for s in samples]
    if targets is not None:
        if len(targets) != len(samples):
            raise ValueError(f"{len(targets)} targets for {len(samples)} samples")
        rows = [{**r, "target": t} for r, t in zip(rows, targets, strict=True)]
    dataset = Dataset.from_list(rows)
    return P3SFTTrainer(
        model=model,
        args=args,
        train_dataset=dataset,
        processing_class=processor,
        data_collator=P3Collator(processor, mode, root),
        callbacks=callbacks or [],
    )
