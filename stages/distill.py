"""distill: rejection-sampling distillation of the P3-GRPO model into a fast or a detailed student (P3-10).

The teacher, ``models/grpo/<grpo.variant>``, answers each train prompt of ``distill.sources`` (at most
``distill.max_train_samples`` per source) ``distill.samples_per_prompt`` times, sampled at
``distill.temperature`` in the mode it was trained in (its ``p3_mode.json``), through the evaluate stage's
generation backend (``HFBackend``). Each answer is scored by the P3 rewards (``params.rewards``, the GRPO
stage's; NAVSIM adds the PDMS term), normalized by the weights of the terms that apply; it is kept when it parses
and reaches ``distill.threshold``. The student starts from the teacher and is fine-tuned on the kept answers by
the SFT stage's trainer (TRL ``SFTTrainer``, ``distill.trainer`` as ``trl.SFTConfig``): ``fast`` on the answers
with their think sections emptied (the paper's fast format) and fast prompts, ``detailed`` on the answers whole.
A detailed student from a fast teacher is refused before anything runs (``training.distill.distill_mode``).

Resuming (``training.resume``): settings are checked first; the checkpoint folder is kept only under the same
fingerprint (teacher weights, prompts, distill / reward params, seed), and it holds ``kept.json`` (the kept
answers and the sampling metrics), so a rerun resumes training without sampling again.
MLflow: run ``distill-<mode>`` with the params, the loss / learning-rate curves, the kept answers and the final
folder as its ``model`` artifact (the register stage finds it by that name).

Reads:  ${common.models_dir}/grpo/<grpo.variant> (+ p3_mode.json), ${common.data_dir}/p3/<source>/samples.parquet
        (cot.parquet for a detailed teacher), ${common.data_dir}/${evaluate.navsim_cases} (NAVSIM: the PDMS term)
Writes: ${common.models_dir}/distill/<mode>/ (p3_mode.json: <mode>), ${common.models_dir}/distill-checkpoints/<mode>/,
        reports/distill/<mode>/{metrics.json,curve.csv}
Run:    python -m stages.distill fast | detailed    (dvc repro distill@fast / distill@detailed)
"""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path

from autodrive_p3.atomic import atomic_path
from autodrive_p3.config import GenerationConfig, Params, load_params, to_dict
from autodrive_p3.data.sources import read_split
from autodrive_p3.policy.budget import resolve_budget
from autodrive_p3.policy.generate import HFBackend
from autodrive_p3.policy.model import load_policy
from autodrive_p3.rewards import build_rewards
from autodrive_p3.tracking import start_run, write_metrics
from autodrive_p3.training.distill import (
    FilterResult,
    Kept,
    distill_mode,
    normalized_rewards,
    rejection_filter,
    repeat,
    rows_of,
)
from autodrive_p3.training.publish import publish_model, publish_skip
from autodrive_p3.training.resume import fingerprint, log_history, resume_point, train_or_restore
from autodrive_p3.training.settings import checked_args
from autodrive_p3.training.sft import TrackerCallback, build_trainer, sft_args

MODES = ("fast", "detailed")
SKIPPED = "skipped.json"  # the folder of a mode not in distill.modes


def _mean(xs: list[float]) -> float:
    return sum(xs) / len(xs) if xs else float("nan")


def _rewards(params: Params):
    cases = None
    if "navsim" in params.distill.sources:
        from autodrive_p3.metrics.metric_case import read_cases_folder

        cases = read_cases_folder(Path(params.common.data_dir) / params.evaluate.navsim_cases)
    return build_rewards(params.rewards, pdms_cases=cases)


def sample_and_filter(params: Params, model, processor, prompts: list, teacher_mode: str, mode: str):
    """The teacher's K answers per prompt, their rewards and the kept ones (:class:`FilterResult`)."""
    cfg, data = params.distill, params.common.data_dir
    budget_samples = [s for src in cfg.sources for s in read_split(data, src, "train", teacher_mode)]
    budget = resolve_budget(cfg.max_new_tokens, processor.tokenizer, budget_samples, teacher_mode)
    # the hf backend in process (the openai fields are unused: one concurrency, no server)
    gen = GenerationConfig("hf", budget, cfg.temperature, cfg.top_p, cfg.batch_size, 1, "", "", 1.0, "")
    drawn = repeat(prompts, cfg.samples_per_prompt)
    generations = HFBackend(model, processor, gen).generate(drawn, teacher_mode)
    texts = [g.text for g in generations]
    funcs, weights = _rewards(params)
    rewards = normalized_rewards(funcs, weights, texts, rows_of(drawn))
    return rejection_filter(drawn, texts, rewards, cfg.threshold, mode), budget


def main(params: Params, mode: str) -> dict[str, float]:
    if mode not in MODES:
        raise ValueError(f"distill: the mode must be one of {MODES} (the dvc.yaml item), got {mode!r}")
    cfg, common = params.distill, params.common
    t0 = time.perf_counter()
    models = Path(common.models_dir)
    variant = params.grpo.variant
    teacher = models / "grpo" / variant
    out, ckpt = models / "distill" / mode, models / "distill-checkpoints" / mode
    report = Path(common.reports_dir) / "distill" / mode
    key = f"distill@{mode}"
    if mode not in cfg.modes:
        return skip(out, ckpt, report, mode, cfg.modes)
    # Everything is checked before a checkpoint is deleted or a model loaded: the modes, the prompts, the settings.
    teacher_mode = distill_mode(teacher, mode, key)
    v = params.grpo.resolve(variant)
    if not (v.history and v.video):
        raise ValueError(
            f"params.yaml: grpo.variant {variant!r} answers without the ego history or the video; distill reads "
            "the full prompt: distill from a full-prompt variant (p3)"
        )
    limit = cfg.max_train_samples
    prompts = [s for src in cfg.sources for s in read_split(common.data_dir, src, "train", teacher_mode, limit)]
    if not prompts:
        raise ValueError(f"no train samples for distill.sources {list(cfg.sources)} in {common.data_dir}/p3")
    args = checked_args(lambda: sft_args(cfg.trainer, ckpt, common.seed), "distill.trainer", cfg.trainer, 1)
    del args
    files = sorted((f.name, f.stat().st_size, f.stat().st_mtime_ns) for f in teacher.glob("*.safetensors"))
    sampling = {k: val for k, val in to_dict(cfg).items() if k != "trainer"}
    extra = {"mode": mode, "teacher_mode": teacher_mode, "seed": common.seed, "teacher": files, "distill": sampling}
    extra["rewards"] = to_dict(params.rewards)
    resume = resume_point(ckpt, fingerprint(cfg.trainer, prompts, teacher, extra))

    model, processor = load_policy(teacher)
    logged = {"distill": to_dict(cfg), "mode": mode, "teacher": str(teacher), "teacher_mode": teacher_mode}
    with start_run(params.tracking, f"distill-{mode}", logged) as tracker:
        kept_file = ckpt / "kept.json"
        t1 = time.perf_counter()
        if kept_file.is_file():  # kept under the same fingerprint only: the same draws, not sampled again
            saved = json.loads(kept_file.read_text())
            by_id = {s.sample_id: s for s in prompts}
            kept = [Kept(by_id[k["sample_id"]], k["target"], k["reward"]) for k in saved["kept"]]
            sampled = saved["metrics"]
        else:
            result, budget = sample_and_filter(params, model, processor, prompts, teacher_mode, mode)
            kept = result.kept
            sampled = {**result.metrics(len(prompts)), "max_new_tokens": float(budget)}
            sampled["sampling_seconds"] = time.perf_counter() - t1
            _check_kept(result, cfg.threshold)
            rows = [{"sample_id": k.sample.sample_id, "target": k.target, "reward": k.reward} for k in kept]
            kept_file.write_text(json.dumps({"metrics": sampled, "kept": rows}, indent=1))
            tracker.log_artifact(kept_file)
        print(
            f"distill@{mode}: kept {len(kept)}/{int(sampled['samples'])} answers (reward all "
            f"{sampled['reward_mean_all']:.3f}, kept {sampled['reward_mean_kept']:.3f})",
            flush=True,
        )
        model.train()
        trainer = build_trainer(
            model,
            processor,
            [k.sample for k in kept],
            cfg.trainer,
            ckpt,
            mode,
            common.seed,
            callbacks=[TrackerCallback(tracker)],
            targets=[k.target for k in kept],
        )
        train_or_restore(trainer, resume)  # resumed at max_steps: nothing more is trained
        publish_model(trainer, processor, out, modes=[mode], mode_key=key)
        history = [h for h in log_history(trainer) if "loss" in h]
        losses = [h["loss"] for h in history]
        k = max(1, len(losses) // 5)
        metrics = {
            "skipped": 0.0,
            **sampled,
            "teacher_detailed": float(teacher_mode == "detailed"),
            "train_loss": _mean(losses),
            "loss_first": _mean(losses[:k]),
            "loss_last": _mean(losses[-k:]),
            "steps": float(trainer.state.global_step),
            "resumed_from_step": float(resume.rsplit("-", 1)[1]) if resume else 0.0,
            "seconds": time.perf_counter() - t0,
        }
        report.mkdir(parents=True, exist_ok=True)
        with atomic_path(report / "curve.csv") as tmp, tmp.open("w", newline="") as f:  # whole or not at all
            w = csv.writer(f)
            w.writerow(["step", "loss", "learning_rate"])
            for h in history:
                w.writerow([h["step"], h["loss"], h.get("learning_rate", "")])
        tracker.log_metrics({f"final/{name}": val for name, val in metrics.items()})
        tracker.log_artifact(out, "model")
        write_metrics(report / "metrics.json", metrics)
    return metrics


def skip(out: Path, ckpt: Path, report: Path, mode: str, modes) -> dict[str, float]:
    """A mode not in ``distill.modes``: a skip record (``training.publish.publish_skip``)."""
    reason = f"distill.modes is {list(modes)}: distill@{mode} was not trained"
    record = {"schema": "p3-distill-skipped/1", "mode": mode, "reason": reason}
    return publish_skip(out, ckpt, report, record, "step,loss,learning_rate")


def _check_kept(result: FilterResult, threshold: float) -> None:
    if not result.kept:
        best = max(result.rewards, default=float("nan"))
        raise ValueError(
            f"params.yaml: distill.threshold: no answer of {len(result.rewards)} reached {threshold} "
            f"({result.parsed} parsed, best reward {best:.3f}): lower it, or draw more (distill.samples_per_prompt)"
        )


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: python -m stages.distill fast|detailed")
    main(load_params(), sys.argv[1])
