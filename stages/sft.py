"""sft: cold-start supervised fine-tuning of the base VLM on the P3 samples (TRL SFTTrainer, answer-only loss).

Trains one model on the train splits of ``sft.sources`` in ``sft.mode`` (fast: labels only; detailed: the P3-CoT)
with ``sft.trainer`` as ``trl.SFTConfig``, after ``sft.text_warmup.steps`` text-only steps (tiny default; 0 at
paper scale). Checkpoints in ``models/sft-checkpoints`` (persisted by DVC) make a
rerun with the same inputs resume from the last one. MLflow: the resolved config, per-step loss / learning-rate
curves, the final folder as the run's ``model`` artifact and (``sft.register``) a registered model version.

Reads:  ${common.models_dir}/base, ${common.data_dir}/p3/<source>/samples.parquet (cot.parquet in detailed mode)
Writes: ${common.models_dir}/sft/ (p3_mode.json: sft.mode), ${common.models_dir}/sft-checkpoints/,
        reports/sft/{metrics.json,curve.csv}
Run:    python -m stages.sft                     (CPU, one process)
        python -m autodrive_p3.launch stages.sft  (the dvc.yaml cmd: params launch: -> accelerate launch +
                                                 DeepSpeed at paper scale; docs/multi-node.md)
"""

from __future__ import annotations

import contextlib
import csv
import os
import time
from pathlib import Path

from autodrive_p3.atomic import atomic_path
from autodrive_p3.config import Params, load_params, to_dict
from autodrive_p3.data.sources import read_split
from autodrive_p3.launch import close_process_group
from autodrive_p3.policy.model import load_policy
from autodrive_p3.tracking import NullTracker, start_run, write_metrics
from autodrive_p3.training.publish import publish_model
from autodrive_p3.training.resume import fingerprint, log_history, resume_point, train_or_restore
from autodrive_p3.training.settings import checked_args
from autodrive_p3.training.sft import (
    TrackerCallback,
    build_trainer,
    last_warmup_history,
    sft_args,
    text_warmup,
    with_history_dropout,
)


def _mean(xs: list[float]) -> float:
    return sum(xs) / len(xs) if xs else float("nan")


def main(params: Params) -> dict[str, float]:
    cfg, common = params.sft, params.common
    t0 = time.perf_counter()
    models = Path(common.models_dir)
    base, out, ckpt = models / "base", models / "sft", models / "sft-checkpoints"
    samples = [
        s
        for source in cfg.sources
        for s in read_split(common.data_dir, source, "train", cfg.mode, cfg.max_train_samples)
    ]
    if not samples:
        raise ValueError(f"no train samples for {list(cfg.sources)} in {common.data_dir}/p3 ({cfg.mode} mode)")
    samples = with_history_dropout(samples, cfg.history_dropout, common.seed)  # the no_history ablation's prompt
    world = int(os.environ.get("WORLD_SIZE", "1"))
    # Every setting is checked before a checkpoint is deleted or a step trained.
    args = checked_args(
        lambda: sft_args(cfg.trainer, ckpt, common.seed), "sft.trainer", cfg.trainer, len(samples), world
    )
    if cfg.text_warmup.steps and world > 1:
        raise ValueError(
            "params.yaml: sft.text_warmup.steps must be 0 under a multi-process launch (tiny default only)"
        )
    model, processor = load_policy(base)
    model.train()
    main_process = int(os.environ.get("RANK", "0")) == 0
    extra = {
        "mode": cfg.mode,
        "seed": common.seed,
        "text_warmup": to_dict(cfg.text_warmup),
        "history_dropout": cfg.history_dropout,
    }
    # The main process resets or checks the checkpoint folder first; the other ranks then find its fingerprint
    # (every rank at once raced: FileExistsError on models/sft-checkpoints under a two-machine launch).
    with args.main_process_first(local=False, desc="checkpoint folder"):
        resume = resume_point(ckpt, fingerprint(cfg.trainer, samples, base, extra))

    logged = {"sft": to_dict(cfg), "model": to_dict(params.model), "common": to_dict(common)}
    run = start_run(params.tracking, "sft", logged) if main_process else contextlib.nullcontext(NullTracker())
    with run as tracker:
        warm = last_warmup_history(ckpt) if resume else []  # the metrics of the warm-up a checkpoint follows
        if cfg.text_warmup.steps and resume is None:  # a checkpoint already holds the warmed-up weights
            t1 = time.perf_counter()

            def log_step(step: int, row: dict[str, float]) -> None:
                tracker.log_metrics({f"warmup/{k}": v for k, v in row.items()}, step=step)
                if step % 50 == 0 or step == cfg.text_warmup.steps:
                    print(f"text warm-up {step}/{cfg.text_warmup.steps}: loss {row['loss']:.3f}", flush=True)

            warm = text_warmup(
                model,
                processor,
                samples,
                cfg.text_warmup,
                cfg.mode,
                common.seed,
                on_step=log_step,
                ckpt_dir=ckpt,  # warmup-<step>/ beside the trainer's checkpoints: a killed warm-up resumes
                save_steps=args.save_steps if args.save_strategy == "steps" else 0,
                rule=params.build_data.command,  # commands of the synthetic ego motions (ego_motion_fraction)
            )
            warm_s = time.perf_counter() - t1
        callback = TrackerCallback(tracker)
        trainer = build_trainer(
            model, processor, samples, cfg.trainer, ckpt, cfg.mode, common.seed, callbacks=[callback]
        )
        train_or_restore(trainer, resume)  # resumed at max_steps: nothing more is trained
        publish_model(trainer, processor, out, modes=[cfg.mode], mode_key="sft.mode")
        # The whole curve: the trainer state restored from the checkpoint holds the steps before the resume.
        history = [h for h in log_history(trainer) if "loss" in h]
        losses = [h["loss"] for h in history]
        k = max(1, len(losses) // 5)  # first / last fifth of the logged steps
        metrics = {
            "train_loss": _mean(losses),  # the whole run, across resumes
            "loss_first": _mean(losses[:k]),
            "loss_last": _mean(losses[-k:]),
            "steps": float(trainer.state.global_step),
            "resumed_from_step": float(resume.rsplit("-", 1)[1]) if resume else 0.0,
            "samples": float(len(samples)),
            "seconds": time.perf_counter() - t0,
        }
        if warm:
            k = max(1, len(warm) // 5)
            metrics |= {
                "warmup_steps": float(len(warm)),
                "warmup_loss_first": _mean([h["loss"] for h in warm[:k]]),
                "warmup_loss_last": _mean([h["loss"] for h in warm[-k:]]),
            }
            if resume is None:  # the time of an earlier attempt's warm-up is not known
                metrics["warmup_seconds"] = warm_s
        if main_process:
            report = Path(common.reports_dir) / "sft"
            report.mkdir(parents=True, exist_ok=True)
            with atomic_path(report / "curve.csv") as tmp, tmp.open("w", newline="") as f:  # whole or not at all
                w = csv.writer(f)
                w.writerow(["step", "loss", "learning_rate"])
                for h in history:
                    w.writerow([h["step"], h["loss"], h.get("learning_rate", "")])
            tracker.log_metrics({f"final/{k}": v for k, v in metrics.items()})
            tracker.log_artifact(out, "model")
            if cfg.register:
                metrics["registered_version"] = float(
                    tracker.register_model(params.tracking.registered_model, "model")
                )
            write_metrics(report / "metrics.json", metrics)
    return metrics


if __name__ == "__main__":
    try:
        main(load_params())
    finally:
        close_process_group()
