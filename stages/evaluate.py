"""evaluate: every policy of ``evaluate.models`` answers the test split of every benchmark; answers are scored.

A policy is a model folder under ``models_dir`` (``base``, ``sft``, ...; answered by the ``evaluate.generation``
backend: hf in process, or openai = a vLLM server of that folder), a registry version (``models:/<name>@champion``
or ``models:/<name>/<version>``, resolved by ``autodrive_p3.registry.resolve_model``; its reports go to
``registry/<name>/<alias>/`` and the run is tagged ``p3.scored/<name> = <version>``) or a baseline
(``constant_velocity``, ``ego_mlp`` trained here on the train split, ``gt``). Scoring
(``autodrive_p3.evaluation.scoring``): nuScenes L2 / collision in ST-P3 and UniAD conventions, NAVSIM PDMS v1
and EPDMS v2 (human filter off / on), perception and prediction scores, unparsable rate (unparsable answers are
planned by the constant-velocity fallback), latency.
A GRPO variant's model (``grpo/<variant>``) answers the prompts it was trained on: no history for no_history, the
last frame as one image for image_only.

Reads:  ${common.models_dir}/<model>, ${common.data_dir}/p3/<benchmark>/samples.parquet (test, train for ego_mlp),
        ${common.data_dir}/p3/nuscenes/occupancy.parquet, NAVSIM metric cases (evaluate.navsim_cases)
Writes: reports/evaluate/<model>/<benchmark>/{metrics.json,timings.json,predictions.parquet},
        reports/evaluate/metrics.json (headline: DVC metrics), all_metrics.json (every sub-metric), timings.json
        (wall clock, seconds, Hz: not tracked by DVC, so identical results leave dvc.lock unchanged)
Run:    python -m stages.evaluate
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import pyarrow as pa

from autodrive_p3.config import Params, flatten, load_params, to_dict
from autodrive_p3.data.sources import read_split
from autodrive_p3.data.store import write_table
from autodrive_p3.evaluation.baselines import BASELINES, BaselinePolicy, EgoMLP
from autodrive_p3.evaluation.reproduction import BENCH_METRICS
from autodrive_p3.evaluation.scoring import (
    navsim_metrics,
    nuscenes_metrics,
    read_cases_folder,
    score_answers,
    summary,
)
from autodrive_p3.policy.budget import resolve_budget
from autodrive_p3.policy.generate import make_backend
from autodrive_p3.registry import is_registry_uri, resolve_model
from autodrive_p3.tracking import start_run, write_metrics


def make_policy(name: str, params: Params):
    cfg, common = params.evaluate, params.common
    if name == "ego_mlp":
        mlps = {}
        for bench in cfg.benchmarks:
            mlps[bench] = EgoMLP(cfg.ego_mlp.hidden, cfg.ego_mlp.epochs, cfg.ego_mlp.lr, common.seed)
            mlps[bench].fit(read_split(common.data_dir, bench, "train", "fast"))
        return BaselinePolicy(name, mlps)
    if name in BASELINES:
        return BaselinePolicy(name)
    model = resolve_model(name, common.models_dir, params.tracking.uri)  # a folder, or models:/<name>@<alias>
    image_only = not prompt_inputs(model.model, params)[1]
    return make_backend(generation_config(params, model.path), model.path, image_only=image_only)


def report_folder(name: str) -> str:
    """A policy's folder under reports/evaluate and its MLflow metric prefix: its name; ``models:/X@a`` ->
    ``registry/X/a`` and ``models:/X/3`` -> ``registry/X/3`` (MLflow names may not hold ``@``)."""
    return "registry/" + name.removeprefix("models:/").replace("@", "/") if is_registry_uri(name) else name


def prompt_inputs(name: str, params: Params) -> tuple[bool, bool]:
    """(history, video) of the prompts ``name`` was trained on: a GRPO variant's, else the full prompt.

    The no_history and image_only ablations are scored on the input they were trained with (paper Table 5).
    """
    variant = name.removeprefix("grpo/")
    if name.startswith("grpo/") and variant in params.grpo.variants:
        v = params.grpo.resolve(variant)
        return bool(v["history"]), bool(v["video"])
    return True, True


def generation_config(params: Params, folder: Path):
    """``evaluate.generation`` with ``max_new_tokens: 0`` resolved from the train answers in ``folder``'s tokenizer."""
    cfg, common = params.evaluate, params.common
    if cfg.generation.max_new_tokens > 0:
        return cfg.generation
    from transformers import AutoTokenizer

    tokenizer = AutoTokenizer.from_pretrained(folder)
    train = [s for b in cfg.benchmarks for s in read_split(common.data_dir, b, "train", cfg.mode)]
    budget = resolve_budget(0, tokenizer, train, cfg.mode)
    return dataclasses.replace(cfg.generation, max_new_tokens=budget)


def headline(results: dict) -> dict:
    """The DVC metrics of ``dvc metrics show``: per policy and benchmark, the reported metrics only (the paper's
    L2 / collision averages, PDMS / EPDMS, perception, prediction, unparsable rate); all_metrics.json has all."""
    return {
        name: {b: {k: v[k] for k in BENCH_METRICS[b] if k in v} for b, v in per.items() if isinstance(v, dict)}
        for name, per in results.items()
    }


def _json_safe(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}


def main(params: Params) -> dict[str, float]:
    cfg, common = params.evaluate, params.common
    out_root = Path(common.reports_dir) / "evaluate"
    data = Path(common.data_dir)
    cases = read_cases_folder(data / cfg.navsim_cases) if "navsim" in cfg.benchmarks else {}
    tests = {b: read_split(data, b, "test", "fast", cfg.max_samples) for b in cfg.benchmarks}
    for b, samples in tests.items():
        if not samples:
            raise ValueError(f"{data}/p3/{b}/samples.parquet: no test samples")
    results: dict[str, dict[str, dict]] = {}
    # the GRPO and reward params of the models it scores: MLflow's compare view lines sweep points up by them
    logged = {"evaluate": to_dict(cfg), "common": to_dict(common), "grpo": to_dict(params.grpo)}
    logged["rewards"] = to_dict(params.rewards)
    # registry references: the version each alias names now is recorded on the run (p3.scored/<name>)
    resolved = {n: resolve_model(n, common.models_dir, params.tracking.uri) for n in cfg.models if is_registry_uri(n)}
    scored = {f"p3.scored/{r.name}": str(r.version) for r in resolved.values()}
    with start_run(params.tracking, "evaluate", logged, scored) as tracker:
        for name in cfg.models:
            t0 = time.perf_counter()
            policy = make_policy(name, params)
            results[name] = {}
            if hasattr(policy, "cfg"):  # a model: the generation budget it ran with
                results[name]["max_new_tokens"] = policy.cfg.max_new_tokens
            history, _ = prompt_inputs(resolved[name].model if name in resolved else name, params)
            for bench, samples in tests.items():
                shown = samples if history else [dataclasses.replace(s, history=()) for s in samples]
                generations = policy.generate(shown, cfg.mode)
                rows = score_answers(samples, generations, policy.perceives)
                metrics = summary(rows)
                if bench == "nuscenes":
                    metrics.update(nuscenes_metrics(rows, samples, data / "p3" / "nuscenes" / "occupancy.parquet"))
                else:
                    bench_metrics, per_sample = navsim_metrics(rows, samples, cases)
                    metrics.update(bench_metrics)
                    for r, p in zip(rows, per_sample, strict=True):
                        r.update(p)
                folder = out_root / report_folder(name) / bench
                folder.mkdir(parents=True, exist_ok=True)
                write_metrics(folder / "metrics.json", _json_safe(metrics))
                write_table(pa.Table.from_pylist(rows), folder / "predictions.parquet")
                prefix = f"{report_folder(name)}/{bench}"
                tracker.log_metrics({f"{prefix}/{k}": v for k, v in metrics.items() if not math.isnan(v)})
                results[name][bench] = _json_safe(metrics)
            results[name]["seconds"] = time.perf_counter() - t0
        # every sub-metric: an ordinary output; timings beside it (not hashed by DVC); the headline: DVC's metric
        write_metrics(out_root / "all_metrics.json", results, timings_path=out_root / "timings.json")
        write_metrics(out_root / "metrics.json", headline(results))
        tracker.log_artifact(out_root / "all_metrics.json")
        tracker.log_artifact(out_root / "timings.json")
    return flatten(results)


if __name__ == "__main__":
    main(load_params())
