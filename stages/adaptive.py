"""adaptive: the adaptive thinking mode (beyond the paper): the model decides per scene whether to reason (P3-10).

1. Warm start from the chain's SFT model (``models/sft``): the SFT stage's trainer (TRL ``SFTTrainer``,
   ``adaptive.sft`` as ``trl.SFTConfig``) on the train prompts of ``adaptive.sources`` (at most
   ``adaptive.max_train_samples`` per source) in the adaptive prompt, a seeded ``adaptive.think_fraction`` of them
   with the detailed target (the P3-CoT, ``cot.parquet``) and the rest with the fast one, so one model writes both
   formats (``training.adaptive.mixed_targets``). The SFT model of the default chain only ever wrote fast answers,
   and no detailed model is built by default (docs/thinking-modes.md), hence this step rather than a distill student.
2. GRPO in adaptive mode from the warm-started model (``training.grpo.build_grpo_trainer``, the video clip in the
   loss; ``adaptive.grpo`` as ``trl.GRPOConfig``): the P3 rewards plus the adaptive term
   (``rewards.adaptive.AdaptiveReward``, weight ``adaptive.bonus``, margin ``adaptive.margin``), and the think
   indicator at weight 0, whose logged mean is the think fraction of the rollouts.

Resuming (``training.resume``): every setting is checked before a checkpoint folder is reset or a model loaded.
Each phase keeps its checkpoints under its fingerprint (the SFT model's weights, the prompts, the adaptive and
reward params, the seed; the GRPO phase's includes the warm start's), so a rerun resumes where it stopped.

Reads:  ${common.models_dir}/sft, ${common.data_dir}/p3/<source>/cot.parquet (train: the prompts, both targets),
        ${common.data_dir}/${evaluate.navsim_cases} (NAVSIM: the PDMS term)
Writes: ${common.models_dir}/adaptive/ (p3_mode.json: ["adaptive"], key "adaptive"),
        ${common.models_dir}/adaptive-checkpoints/{sft,warm,grpo}/, reports/adaptive/{metrics.json,curve.csv};
        MLflow run ``adaptive`` (params, the warm start's loss, the GRPO curves, the folder as its ``model`` artifact)
Run:    python -m stages.adaptive    (dvc repro adaptive)
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

from datasets import Dataset

from autodrive_p3.answer import thinks
from autodrive_p3.atomic import atomic_path
from autodrive_p3.config import Params, load_params, to_dict
from autodrive_p3.data.sources import read_split
from autodrive_p3.policy.model import load_policy
from autodrive_p3.tracking import start_run, write_metrics
from autodrive_p3.training.adaptive import VARIANT, adaptive_rewards, grpo_params, mixed_targets
from autodrive_p3.training.grpo import (
    CollapseDetector,
    CurveCallback,
    build_grpo_trainer,
    curve_row,
    grpo_args,
    grpo_rows,
)
from autodrive_p3.training.publish import publish_model, publish_skip
from autodrive_p3.training.resume import fingerprint, log_history, resume_point, train_or_restore
from autodrive_p3.training.settings import checked_args
from autodrive_p3.training.sft import TrackerCallback, build_trainer, sft_args

MODE = "adaptive"


def _mean(xs: list[float]) -> float:
    return sum(xs) / len(xs) if xs else float("nan")


def _metric_cases(params: Params) -> dict[str, dict] | None:
    if "navsim" not in params.adaptive.sources:
        return None
    from autodrive_p3.metrics.metric_case import read_cases_folder

    return read_cases_folder(Path(params.common.data_dir) / params.evaluate.navsim_cases)


class _Prefixed:
    """The tracker's ``log_metrics`` with names under ``prefix``: the warm start's loss apart from the GRPO curves."""

    def __init__(self, tracker, prefix: str) -> None:
        self.tracker, self.prefix = tracker, prefix

    def log_metrics(self, metrics: dict[str, float], step: int | None = None) -> None:
        self.tracker.log_metrics({f"{self.prefix}{k}": v for k, v in metrics.items()}, step=step)


def _first_last(rows: list[dict], key: str) -> tuple[float, float]:
    vals = [r[key] for r in rows if key in r]
    k = max(1, len(vals) // 5)
    return _mean(vals[:k]), _mean(vals[-k:])


def main(params: Params) -> dict[str, float]:
    cfg, common = params.adaptive, params.common
    t0 = time.perf_counter()
    models = Path(common.models_dir)
    start, out, ckpt = models / "sft", models / "adaptive", models / "adaptive-checkpoints"
    report = Path(common.reports_dir) / "adaptive"
    if not cfg.train:
        return skip(out, ckpt, report)
    # Everything is checked before a checkpoint is deleted or a model loaded: the prompts and both trainers.
    prompts = [
        s for src in cfg.sources for s in read_split(common.data_dir, src, "train", MODE, cfg.max_train_samples)
    ]
    if not prompts:
        raise ValueError(f"no train samples for adaptive.sources {list(cfg.sources)} in {common.data_dir}/p3")
    if not (start / "config.json").is_file():
        raise FileNotFoundError(f"{start}/: no model to start from (the sft stage writes it): dvc repro sft")
    sft_ckpt, warm, grpo_ckpt = ckpt / "sft", ckpt / "warm", ckpt / "grpo"
    checked_args(lambda: sft_args(cfg.sft, sft_ckpt, common.seed), "adaptive.sft", cfg.sft, len(prompts))
    gparams = grpo_params(params)
    funcs, weights = adaptive_rewards(params, _metric_cases(params))
    checked_args(
        lambda: grpo_args(gparams, VARIANT, grpo_ckpt, weights, completion_budget=1),
        "adaptive.grpo",
        cfg.grpo,
        lambda a: len(prompts) * a.num_generations,
    )
    targets = mixed_targets(prompts, cfg.think_fraction, common.seed)
    files = sorted((f.name, f.stat().st_size, f.stat().st_mtime_ns) for f in start.glob("*.safetensors"))
    settings = {k: v for k, v in to_dict(cfg).items() if k not in ("sft", "grpo")}
    extra = {"seed": common.seed, "start": files, "adaptive": settings, "rewards": to_dict(params.rewards)}
    warm_print = fingerprint(cfg.sft, prompts, start, {**extra, "targets": targets})
    resume_sft = resume_point(sft_ckpt, warm_print)
    logged = {"adaptive": to_dict(cfg), "rewards": to_dict(params.rewards), "start": str(start)}
    with start_run(params.tracking, "adaptive", logged) as tracker:
        # 1. warm start: both formats on the adaptive prompt
        model, processor = load_policy(start)
        model.train()
        t1 = time.perf_counter()
        logger = TrackerCallback(_Prefixed(tracker, "sft/"))
        trainer = build_trainer(
            model, processor, prompts, cfg.sft, sft_ckpt, MODE, common.seed, callbacks=[logger], targets=targets
        )
        train_or_restore(trainer, resume_sft)
        publish_model(trainer, processor, warm, modes=[MODE], mode_key="adaptive")
        sft_rows = [
            {"phase": "sft", "step": h["step"], "loss": h["loss"], "learning_rate": h.get("learning_rate", "")}
            for h in log_history(trainer)
            if "loss" in h
        ]
        sft_steps, sft_s = trainer.state.global_step, time.perf_counter() - t1
        del trainer, model

        # 2. GRPO in adaptive mode: the P3 rewards + the adaptive term
        resume_grpo = resume_point(grpo_ckpt, fingerprint(cfg.grpo, prompts, warm, {**extra, "warm": warm_print}))
        t2 = time.perf_counter()
        names = [f.__name__ for f in funcs]
        curves = CurveCallback(tracker, names, CollapseDetector(gparams.grpo.collapse_kl, 1.0), log_checkpoints=False)
        trainer = build_grpo_trainer(
            gparams,
            VARIANT,
            warm,
            Dataset.from_list(grpo_rows(prompts, MODE)),
            grpo_ckpt,
            funcs,
            weights,
            callbacks=[curves],
            budget_samples=prompts,
        )
        train_or_restore(trainer, resume_grpo)
        publish_model(trainer, trainer.processing_class, out, modes=[MODE], mode_key="adaptive")
        curve = []  # the whole GRPO curve: a resumed trainer's state holds the steps before the resume
        for entry in log_history(trainer):
            row = curve_row(entry, names)
            if "reward/total" in row:
                curve.append({"phase": "grpo", "step": entry["step"], **row})

        loss_first, loss_last = _first_last(sft_rows, "loss")
        thinks_first, thinks_last = _first_last(curve, "reward/thinks")
        metrics = {
            "skipped": 0.0,
            "prompts": float(len(prompts)),
            "detailed_targets": float(sum(bool(thinks(t)) for t in targets)),  # warm-start targets that reason
            "sft_steps": float(sft_steps),
            "sft_loss_first": loss_first,
            "sft_loss_last": loss_last,
            "grpo_steps": float(trainer.state.global_step),
            "max_completion_length": float(trainer.args.max_completion_length),
            "think_fraction_first": thinks_first,  # of the GRPO rollouts (first / last fifth of the steps)
            "think_fraction_last": thinks_last,
            "reward_mean": _mean([r["reward/total"] for r in curve]),
            "adaptive_bonus_mean": _mean([r["reward/adaptive"] for r in curve if "reward/adaptive" in r]),
            "resumed_from_step": float(resume_grpo.rsplit("-", 1)[1]) if resume_grpo else 0.0,
            "sft_seconds": sft_s,
            "grpo_seconds": time.perf_counter() - t2,
            "seconds": time.perf_counter() - t0,
        }
        report.mkdir(parents=True, exist_ok=True)
        rows = sft_rows + curve
        keys = ["phase", "step", *sorted({k for r in rows for k in r} - {"phase", "step"})]
        with atomic_path(report / "curve.csv") as tmp, tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keys)
            w.writeheader()
            w.writerows(rows)
        tracker.log_metrics({f"final/{k}": v for k, v in metrics.items()})
        tracker.log_artifact(out, "model")
        write_metrics(report / "metrics.json", metrics)
    return metrics


def skip(out: Path, ckpt: Path, report: Path) -> dict[str, float]:
    """``adaptive.train: false``: a skip record (``training.publish.publish_skip``)."""
    record = {
        "schema": "p3-adaptive-skipped/1",
        "reason": "adaptive.train is false: the adaptive model was not trained",
    }
    return publish_skip(out, ckpt, report, record, "phase,step")


if __name__ == "__main__":
    main(load_params())
