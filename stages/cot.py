"""cot: P3-CoT synthesis: a teacher writes the three think sections, the rule-based filter keeps consistent chains.

For every ``cot.sources`` entry, the samples of ``cot.splits`` in ``${common.data_dir}/p3/<source>/samples.parquet``
go through :func:`autodrive_p3.data.cot.synthesize` with the ``cot.teacher`` teacher: ``template`` (offline, from
the labels; the embedded default) or ``openai`` (an OpenAI-compatible server such as ``vllm serve`` of
``infra/vllm/teacher.yaml``; ``cot.openai``). The openai teacher's responses are cached under
``${common.data_dir}/p3/<source>/cot_cache/`` (a persistent DVC output), so a rerun only asks for what is missing.

Reads:  ${common.data_dir}/p3/{nuscenes,navsim}/samples.parquet (+ the frames they name, for the openai teacher)
Writes: ${common.data_dir}/p3/<source>/cot.parquet (verified CoT), cot_fast.parquet (same samples, empty think),
        reports/cot/metrics.json (flat, DVC metrics), reports/cot/report.json (per-source details: pass rate per
        stage, failures by reason, length statistics, tokens), MLflow run "cot"
Run:    python -m stages.cot
"""

from __future__ import annotations

import time
from pathlib import Path

from autodrive_p3.config import Params, load_params, to_dict
from autodrive_p3.data.cot import CotChecks, TemplateTeacher, fast_view, synthesize
from autodrive_p3.data.cot.openai_teacher import OpenAITeacher
from autodrive_p3.data.store import read_samples, write_samples
from autodrive_p3.tracking import start_run, write_metrics


def main(params: Params) -> dict[str, float]:
    cfg, data = params.cot, Path(params.common.data_dir)
    checks = CotChecks(cfg.iou_threshold, cfg.trajectory_tol_m, cfg.max_attempts)
    metrics: dict[str, float] = {}
    details: dict[str, dict] = {}
    for source in cfg.sources:
        root = data / "p3" / source
        (root / "cot_cache").mkdir(parents=True, exist_ok=True)  # a DVC output even when the template runs
        samples = [s for s in read_samples(root / "samples.parquet") if s.split in cfg.splits]
        if cfg.teacher == "openai":
            teacher = OpenAITeacher(cfg.openai, cache_dir=root / "cot_cache", image_root=".")
        else:
            teacher = TemplateTeacher()
        t0 = time.perf_counter()
        result = synthesize(samples, teacher, checks)
        seconds = time.perf_counter() - t0
        write_samples(result.kept, root / "cot.parquet")
        write_samples(fast_view(result.kept), root / "cot_fast.parquet")
        report = {**result.report, "seconds": seconds, "teacher": teacher.name}
        if isinstance(teacher, OpenAITeacher):
            report["requests"] = teacher.stats
        details[source] = report
        for key in ("samples", "kept", "dropped", "pass_rate", "prompt_tokens", "completion_tokens"):
            metrics[f"{source}_{key}"] = float(report[key])
        for stage, rate in report["first_try_pass_rate"].items():
            metrics[f"{source}_first_try_pass_rate_{stage}"] = float(rate)
        for section in ("think_perception", "think_prediction", "think_planning"):
            metrics[f"{source}_{section}_chars_mean"] = report[f"{section}_chars"]["mean"]
        metrics[f"{source}_seconds"] = seconds

    out = Path(params.common.reports_dir) / "cot"
    out.mkdir(parents=True, exist_ok=True)
    write_metrics(out / "metrics.json", metrics)
    write_metrics(out / "report.json", details)
    logged = {"cot": to_dict(cfg), "common": to_dict(params.common)}
    with start_run(params.tracking, "cot", logged) as tracker:
        tracker.log_metrics(metrics)
        tracker.log_artifact(out / "report.json")
    return metrics


if __name__ == "__main__":
    main(load_params())
