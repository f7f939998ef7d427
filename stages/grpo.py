"""grpo: P3-GRPO from the SFT model (TRL GRPOTrainer with the video clip in the loss), one variant per run.

The variant (``grpo.variants``: P3-GRPO ``p3`` and the paper's ablations) overrides reward weights, TRL settings
(``grpo.trainer`` -> ``trl.GRPOConfig``) or the prompt (no history, image only). Rewards are
``autodrive_p3.rewards`` with ``params.rewards`` weights; NAVSIM rows add the PDMS term against their metric
case. The held-out reward (``grpo.eval_split``, ``grpo.eval_samples`` prompts per source, same rewards and group
size) is measured before and after, and every ``trainer.eval_steps`` with ``trainer.eval_strategy: steps``. A
collapse (KL or reward, ``grpo.collapse_*``) is flagged and logged, never fatal.
Checkpoints every ``save_steps`` go to ``models/grpo-checkpoints/<variant>`` (kept by DVC, logged to MLflow); a
rerun resumes from the last one.

Reads:  ${common.models_dir}/sft (its p3_mode.json: grpo.mode auto follows it, a contradicting grpo.mode is refused),
        ${common.data_dir}/p3/<source>/samples.parquet (cot.parquet in detailed mode),
        ${common.data_dir}/${evaluate.navsim_cases}/*.jsonl (NAVSIM only: the PDMS term)
Writes: ${common.models_dir}/grpo/<variant>/ (p3_mode.json), ${common.models_dir}/grpo-checkpoints/<variant>/,
        reports/grpo/<variant>/{metrics.json,curve.csv}; MLflow run grpo-<variant> (curves, checkpoints, model)
Run:    python -m stages.grpo [variant]          (default: grpo.variant; CPU, HF rollouts)
        dvc repro grpo                           (the default variant)
        dvc exp run -S 'ablations.run=[no_kl]' ablations/dvc.yaml:grpo@no_kl  (one ablation; docs/grpo.md)
        python -m autodrive_p3.launch stages.grpo p3   (the dvc.yaml cmd; accelerate launch at paper scale)
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

from datasets import Dataset

from autodrive_p3.atomic import atomic_path
from autodrive_p3.config import Params, load_params, to_dict
from autodrive_p3.launch import close_process_group
from autodrive_p3.policy.trained_mode import resolve_mode
from autodrive_p3.tracking import NullTracker, start_run, write_metrics
from autodrive_p3.training.grpo import (
    CollapseDetector,
    CurveCallback,
    build_grpo_trainer,
    curve_row,
    grpo_args,
    grpo_rows,
    held_out_row,
    params_rewards,
)
from autodrive_p3.training.publish import publish_model
from autodrive_p3.training.resume import fingerprint, log_history, resume_point, train_or_restore
from autodrive_p3.training.settings import checked_args


def _samples(params: Params, split: str, limit: int) -> list:
    from autodrive_p3.data.sources import read_split

    cfg = params.grpo
    return [s for src in cfg.sources for s in read_split(params.common.data_dir, src, split, cfg.mode, limit)]


def _metric_cases(params: Params) -> dict[str, dict] | None:
    if "navsim" not in params.grpo.sources:
        return None
    from autodrive_p3.metrics.metric_case import read_cases_folder

    return read_cases_folder(Path(params.common.data_dir) / params.evaluate.navsim_cases)  # what evaluation scores


def _held_out(trainer, prefix: str, logs: dict | None = None) -> dict[str, float]:
    if trainer.eval_dataset is None:
        return {}
    logs = trainer.evaluate() if logs is None else logs
    out = {f"{prefix}/reward": logs["eval_reward"]}
    out.update(
        {
            f"{prefix}/{k.split('/')[1]}": v
            for k, v in logs.items()
            if k.startswith("eval_rewards/") and k.endswith("/mean")
        }
    )
    return out


def _mean(xs: list[float]) -> float:
    return sum(xs) / len(xs) if xs else 0.0


def metrics_step(checkpoint: str) -> int:
    return int(checkpoint.rsplit("-", 1)[1])


def main(params: Params, variant: str | None = None) -> dict[str, float]:
    cfg, common = params.grpo, params.common
    variant = variant or cfg.variant
    v = cfg.resolve(variant)  # raises on an unknown variant
    t0 = time.perf_counter()
    models, report = Path(common.models_dir), Path(common.reports_dir) / "grpo" / variant
    sft, out, ckpt = models / "sft", models / "grpo" / variant, models / "grpo-checkpoints" / variant
    # One mode per chain: grpo.mode auto follows the SFT model's recorded mode; a contradicting one is refused.
    mode = resolve_mode(sft, cfg.mode, "grpo.mode", default=params.sft.mode)
    cfg = dataclasses.replace(cfg, mode=mode)
    params = dataclasses.replace(params, grpo=cfg)
    train_samples = _samples(params, "train", cfg.max_train_samples)
    held_samples = _samples(params, cfg.eval_split, cfg.eval_samples) if cfg.eval_samples else []
    train = grpo_rows(train_samples, cfg.mode, v.history, v.video)
    held = grpo_rows(held_samples, cfg.mode, v.history, v.video)
    if not train:
        raise ValueError(f"no train samples for {list(cfg.sources)} in {common.data_dir}/p3 ({cfg.mode} mode)")
    funcs, weights = params_rewards(params, _metric_cases(params))
    # Every setting is checked before a checkpoint is deleted or a step trained (a derived completion budget is
    # only known with the model's tokenizer; any positive stand-in checks the rest).
    section = "grpo.trainer" if variant == cfg.variant else f"grpo.trainer (+ grpo.variants.{variant}.trainer)"
    args = checked_args(
        lambda: grpo_args(params, variant, ckpt, [1.0] * len(funcs), completion_budget=1),
        section,
        v.trainer,
        lambda a: len(train) * a.num_generations,  # completions per epoch
        int(os.environ.get("WORLD_SIZE", "1")),
    )
    # A checkpoint is resumed only if it was trained from the same inputs (a sweep point starts afresh).
    files = sorted((f.name, f.stat().st_size, f.stat().st_mtime_ns) for f in sft.glob("*.safetensors"))
    resolved = dataclasses.asdict(v)  # the fingerprint and MLflow read plain data
    extra = {
        "variant": resolved,
        "rewards": to_dict(params.rewards),
        "mode": cfg.mode,
        "seed": common.seed,
        "sft": files,
    }
    with args.main_process_first(local=False, desc="checkpoint folder"):  # rank 0 resets it, the others follow
        resume = resume_point(ckpt, fingerprint(v.trainer, train_samples, sft, extra))
    main_process = int(os.environ.get("RANK", "0")) == 0
    logged = {"grpo": to_dict(cfg), "variant": variant, "resolved": resolved, "rewards": to_dict(params.rewards)}
    run = (
        start_run(params.tracking, f"grpo-{variant}", logged)
        if main_process
        else contextlib.nullcontext(NullTracker())
    )
    with run as tracker:
        detector = CollapseDetector(cfg.collapse_kl, cfg.collapse_drop)
        curves = CurveCallback(tracker, [f.__name__ for f in funcs], detector, log_checkpoints=main_process)
        trainer = build_grpo_trainer(
            params,
            variant,
            sft,
            Dataset.from_list(train),
            ckpt,
            funcs,
            weights,
            eval_dataset=Dataset.from_list(held) if held else None,
            callbacks=[curves],
            budget_samples=_samples(params, "train", 0),  # the whole train split sets a derived completion budget
        )
        before_file = ckpt / "held_out_before.json"  # measured once per fingerprint, kept across resumes
        # Under DeepSpeed the held-out reward is measured inside training: before it, ZeRO-1/2 refuse ("ZeRO
        # inference only makes sense with ZeRO Stage 3") and ZeRO-3 builds an engine without an optimizer that
        # the training step then fails on ('NoneType' object has no attribute 'backward'). There the trainer's
        # step-0 evaluation (eval_on_start) is the "before".
        in_training = trainer.is_deepspeed_enabled
        before = json.loads(before_file.read_text()) if resume and before_file.is_file() else None
        if before is None and in_training and trainer.eval_dataset is not None:
            trainer.args.eval_on_start = True
        elif before is None:
            before = _held_out(trainer, "before")  # every rank: evaluation is collective
        train_or_restore(trainer, resume)  # resumed at max_steps: nothing more is trained
        if before is None:
            first = next(e for e in log_history(trainer) if "eval_reward" in e)
            before = _held_out(trainer, "before", first)
        if main_process:
            before_file.write_text(json.dumps(before))
        # "after": a held-out evaluation of the final weights. When the trainer's own schedule evaluated at the last
        # step (eval_strategy: steps, max_steps a multiple of eval_steps), that one is those weights' measurement;
        # a second pass would cost as much again (~30 s of each demo GRPO run) for another sampling of it.
        evals = [e for e in log_history(trainer) if "eval_reward" in e]
        final = (
            evals[-1]
            if evals and trainer.state.global_step > 0 and evals[-1]["step"] == trainer.state.global_step
            else None
        )
        after = _held_out(trainer, "after", final)
        # The whole curve: the trainer state restored from the checkpoint holds the steps before the resume.
        rows, detector = [], CollapseDetector(cfg.collapse_kl, cfg.collapse_drop)  # replayed over the whole run
        history = log_history(trainer)
        for entry in history:
            row = curve_row(entry, [f.__name__ for f in funcs])
            if "reward/total" in row:
                rows.append({"step": entry["step"], **row, "collapsed": float(detector.update(entry["step"], row))})
        # Held-out rewards measured during training (eval_strategy: steps; `evals`, read before a separate "after"
        # pass was logged) are curve points; the step-0 one ("before") is only before/*.
        by_step = {r["step"]: r for r in rows}
        for e in evals:
            if e["step"] > 0:
                held = held_out_row(e)
                by_step.setdefault(e["step"], {"step": e["step"]}).update(held)
        rows = sorted(by_step.values(), key=lambda r: r["step"])
        metrics = {
            "train_loss": _mean([r["loss"] for r in rows if "loss" in r]),  # the whole run, across resumes
            "steps": float(trainer.state.global_step),
            "resumed_from_step": float(metrics_step(resume)) if resume else 0.0,
            "samples": float(len(train)),
            "reference_model": float(trainer.ref_model is not None),
            "max_completion_length": float(trainer.args.max_completion_length),
            "collapsed": float(detector.step is not None),
            "collapse_step": float(-1 if detector.step is None else detector.step),
            **{f"last/{k}": val for k, val in (rows[-1] if rows else {}).items() if k != "step"},
            **before,
            **after,
            "seconds": time.perf_counter() - t0,
        }
        publish_model(trainer, trainer.processing_class, out, modes=[mode], mode_key="grpo.mode")
        if main_process:
            report.mkdir(parents=True, exist_ok=True)
            keys = sorted({k for r in rows for k in r} - {"step"})
            with atomic_path(report / "curve.csv") as tmp, tmp.open("w", newline="") as f:  # whole or not at all
                w = csv.DictWriter(f, fieldnames=["step", *keys])
                w.writeheader()
                w.writerows(rows)
            tracker.log_metrics({f"final/{k}": val for k, val in metrics.items()})
            tracker.log_artifact(out, "model")
            write_metrics(report / "metrics.json", metrics)
    return metrics


if __name__ == "__main__":
    try:
        main(load_params(), *sys.argv[1:2])
    finally:
        close_process_group()
