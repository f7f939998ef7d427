"""evaluate: every policy of ``evaluate.models`` answers the test split of every benchmark; answers are scored.

A policy is a model folder under ``models_dir`` (``base``, ``sft``, ...; answered by the ``evaluate.generation``
backend: hf in process, or openai = a vLLM server of that folder) or a baseline (``constant_velocity``,
``ego_mlp`` trained here on the train split, ``gt``). Scoring (``autodrive_p3.evaluation.scoring``): nuScenes L2 /
collision in ST-P3 and UniAD conventions, NAVSIM PDMS v1 and EPDMS v2 (human filter off / on), perception and
prediction scores, unparsable rate (unparsable answers are planned by the constant-velocity fallback), latency.
A GRPO variant's model (``grpo/<variant>``) answers the prompts it was trained on: no history for no_history, the
last frame as one image for image_only.
Thinking modes (``evaluate.modes``): a model folder is scored in each listed mode it was trained for (its
``p3_mode.json``, ``policy.trained_mode``; none of them: refused, naming the keys); a folder without a record
(the untrained base model) in the modes of the trained folders beside it (none: ``sft.mode``); a baseline once.
A model's first mode is reported as ``<model>``, each further one as ``<model>@<mode>`` (MLflow:
``<model>:<mode>``); ``reports/evaluate/runtime.md`` is the runtime table (per model and mode: L2 / collision or
PDMS, Hz, latency mean / p90, generated tokens).

Reads:  ${common.models_dir}/<model>, ${common.data_dir}/p3/<benchmark>/samples.parquet (test, train for ego_mlp),
        ${common.data_dir}/p3/nuscenes/occupancy.parquet, NAVSIM metric cases (evaluate.navsim_cases),
        ${common.data_dir}/p3/<benchmark>/cot.parquet (train: the detailed-mode token budget)
Writes: reports/evaluate/<model>[@<mode>]/<benchmark>/{metrics.json,predictions.parquet},
        reports/evaluate/metrics.json, reports/evaluate/runtime.md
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
from autodrive_p3.evaluation.runtime import runtime_markdown
from autodrive_p3.evaluation.scoring import (
    navsim_metrics,
    nuscenes_metrics,
    read_cases_folder,
    score_answers,
    summary,
)
from autodrive_p3.policy.budget import resolve_budget
from autodrive_p3.policy.generate import make_backend
from autodrive_p3.policy.trained_mode import read_trained_mode, scored_modes
from autodrive_p3.tracking import start_run, write_metrics


def make_policy(name: str, params: Params, mode: str | None = None):
    cfg, common = params.evaluate, params.common
    if name == "ego_mlp":
        mlps = {}
        for bench in cfg.benchmarks:
            mlps[bench] = EgoMLP(cfg.ego_mlp.hidden, cfg.ego_mlp.epochs, cfg.ego_mlp.lr, common.seed)
            mlps[bench].fit(read_split(common.data_dir, bench, "train", "fast"))
        return BaselinePolicy(name, mlps)
    if name in BASELINES:
        return BaselinePolicy(name)
    folder = Path(common.models_dir) / name
    gen = generation_config(params, folder, mode)
    return make_backend(gen, folder, image_only=not prompt_inputs(name, params)[1])


def model_modes(params: Params) -> dict[str, list[str]]:
    """The modes each of ``evaluate.models`` is scored in (module doc); every folder is checked before any runs."""
    cfg, models = params.evaluate, Path(params.common.models_dir)
    folders = [n for n in cfg.models if n not in BASELINES]
    records = [read_trained_mode(models / n) for n in folders]
    chain = [m for m in cfg.modes if any(r is not None and m in r.modes for r in records)]
    if not chain:  # no trained folder to follow: the chain's own setting
        chain = [params.sft.mode] if params.sft.mode in cfg.modes else list(cfg.modes)
    out = {n: scored_modes(models / n, cfg.modes, "evaluate.modes", chain) for n in folders}
    return {n: out.get(n) or chain[:1] for n in cfg.models}  # a baseline once: its answers ignore the mode


def prompt_inputs(name: str, params: Params) -> tuple[bool, bool]:
    """(history, video) of the prompts ``name`` was trained on: a GRPO variant's, else the full prompt.

    The no_history and image_only ablations are scored on the input they were trained with (paper Table 5).
    """
    variant = name.removeprefix("grpo/")
    if name.startswith("grpo/") and variant in params.grpo.variants:
        v = params.grpo.resolve(variant)
        return bool(v["history"]), bool(v["video"])
    return True, True


def generation_config(params: Params, folder: Path, mode: str | None = None):
    """``evaluate.generation`` with ``max_new_tokens: 0`` resolved from the train answers of ``mode`` (default: the
    first of ``evaluate.modes``) in ``folder``'s tokenizer."""
    cfg, common = params.evaluate, params.common
    mode = mode or cfg.modes[0]
    if cfg.generation.max_new_tokens > 0:
        return cfg.generation
    from transformers import AutoTokenizer

    tokenizer = AutoTokenizer.from_pretrained(folder)
    train = [s for b in cfg.benchmarks for s in read_split(common.data_dir, b, "train", mode)]
    budget = resolve_budget(0, tokenizer, train, mode)
    return dataclasses.replace(cfg.generation, max_new_tokens=budget)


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
    modes = model_modes(params)  # a mismatched mode is refused here, before any model loads
    results: dict[str, dict[str, dict]] = {}
    runtime: list[dict] = []
    logged = {"evaluate": to_dict(cfg), "common": to_dict(common)}
    with start_run(params.tracking, "evaluate", logged) as tracker:
        for name, mode, entry in [
            (n, m, n if k == 0 else f"{n}@{m}") for n in cfg.models for k, m in enumerate(modes[n])
        ]:
            t0 = time.perf_counter()
            if entry == name:
                policy = make_policy(name, params, mode)
            results[entry] = {}
            if hasattr(policy, "cfg"):  # a model: the generation budget of this mode
                policy.cfg = generation_config(params, Path(common.models_dir) / name, mode)
                results[entry]["max_new_tokens"] = policy.cfg.max_new_tokens
                runtime.append({"model": name, "mode": mode})
            history, _ = prompt_inputs(name, params)
            for bench, samples in tests.items():
                shown = samples if history else [dataclasses.replace(s, history=()) for s in samples]
                generations = policy.generate(shown, mode)
                rows = score_answers(samples, generations, policy.perceives)
                metrics = summary(rows)
                if bench == "nuscenes":
                    metrics.update(nuscenes_metrics(rows, samples, data / "p3" / "nuscenes" / "occupancy.parquet"))
                else:
                    bench_metrics, per_sample = navsim_metrics(rows, samples, cases)
                    metrics.update(bench_metrics)
                    for r, p in zip(rows, per_sample, strict=True):
                        r.update(p)
                folder = out_root / entry / bench
                folder.mkdir(parents=True, exist_ok=True)
                write_metrics(folder / "metrics.json", _json_safe(metrics))
                write_table(pa.Table.from_pylist(rows), folder / "predictions.parquet")
                logged_as = entry.replace("@", ":")  # MLflow metric names allow no "@"
                tracker.log_metrics({f"{logged_as}/{bench}/{k}": v for k, v in metrics.items() if not math.isnan(v)})
                results[entry][bench] = _json_safe(metrics)
                if hasattr(policy, "cfg"):
                    runtime[-1][bench] = results[entry][bench]
            results[entry]["seconds"] = time.perf_counter() - t0
        write_metrics(out_root / "metrics.json", results)
        (out_root / "runtime.md").write_text(runtime_markdown(runtime, cfg.benchmarks, cfg.generation.backend))
        tracker.log_artifact(out_root / "metrics.json")
        tracker.log_artifact(out_root / "runtime.md")
    return flatten(results)


if __name__ == "__main__":
    main(load_params())
