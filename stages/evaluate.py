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
Thinking modes (``evaluate.modes``): a model folder is scored in each listed mode it was trained for (its
``p3_mode.json``, ``policy.trained_mode``; none of them: refused, naming the keys); a folder without a record
(the untrained base model) in the modes of the trained folders beside it (none: ``sft.mode``); a baseline once.
A model's first mode is reported as ``<model>``, each further one as ``<model>@<mode>`` (MLflow:
``<model>:<mode>``); ``reports/evaluate/runtime.md`` is the runtime table (per model and mode: L2 / collision or
PDMS, Hz, latency mean / p90, generated tokens).

Reads:  ${common.models_dir}/<model>, ${common.data_dir}/p3/<benchmark>/samples.parquet (test, train for ego_mlp),
        ${common.data_dir}/p3/nuscenes/occupancy.parquet, NAVSIM metric cases (evaluate.navsim_cases),
        ${common.data_dir}/p3/<benchmark>/cot.parquet (train: the detailed-mode token budget)
Writes: reports/evaluate/<model>[@<mode>]/<benchmark>/{metrics.json,timings.json}, reports/evaluate/metrics.json
        (headline: DVC metrics), all_metrics.json (every sub-metric), timings.json and runtime.md (wall clock,
        seconds, Hz: not tracked by DVC, so identical results leave dvc.lock unchanged), and the answers and
        per-sample scores reports/evaluate/predictions/<model>[@<mode>]/<benchmark>.parquet (a cached DVC output).
        A registry reference ``models:/X@alias`` reports under ``registry/X/alias``.
        Nothing is written before every policy is scored; the predictions folder is swapped in whole and the
        headline metrics.json (git-tracked, DVC ``persist``) comes last, so a failed run leaves the last good one.
Run:    python -m stages.evaluate
"""

from __future__ import annotations

import math
import os
import shutil
import time
from pathlib import Path

import pyarrow as pa

from autodrive_p3.config import Params, flatten, load_params, to_dict
from autodrive_p3.data.sources import read_split
from autodrive_p3.data.store import write_table
from autodrive_p3.evaluation.reproduction import BENCH_METRICS
from autodrive_p3.evaluation.run import (
    answer,
    generation_config,
    json_safe,
    make_policy,
    predictions_path,
    prompt_inputs,
    resolve_model,
    score_benchmark,
)
from autodrive_p3.evaluation.runtime import runtime_markdown
from autodrive_p3.evaluation.scoring import read_cases_folder
from autodrive_p3.policy.trained_mode import model_modes, scored_entry
from autodrive_p3.registry import is_registry_uri
from autodrive_p3.registry import resolve_model as resolve_reference
from autodrive_p3.tracking import start_run, write_metrics


def report_folder(entry: str) -> str:
    """A policy's folder under reports/evaluate and its MLflow metric prefix: its entry (``<model>[@<mode>]``, in
    MLflow ``<model>:<mode>``: its names may not hold ``@``); ``models:/X@a`` -> ``registry/X/a`` and ``models:/X/3``
    -> ``registry/X/3``."""
    if is_registry_uri(entry):
        return "registry/" + entry.removeprefix("models:/").replace("@", "/")
    return entry


def headline(results: dict) -> dict:
    """The DVC metrics of ``dvc metrics show``: per policy and benchmark, the reported metrics only (the paper's
    L2 / collision averages, PDMS / EPDMS, perception, prediction, unparsable rate); all_metrics.json has all."""
    return {
        name: {b: {k: v[k] for k in BENCH_METRICS[b] if k in v} for b, v in per.items() if isinstance(v, dict)}
        for name, per in results.items()
    }


def main(params: Params) -> dict[str, float]:
    cfg, common = params.evaluate, params.common
    out_root = Path(common.reports_dir) / "evaluate"
    data = Path(common.data_dir)
    cases = read_cases_folder(data / cfg.navsim_cases) if "navsim" in cfg.benchmarks else {}
    tests = {b: read_split(data, b, "test", "fast", cfg.max_samples) for b in cfg.benchmarks}
    for b, samples in tests.items():
        if not samples:
            raise ValueError(f"{data}/p3/{b}/samples.parquet: no test samples")
    train = {b: read_split(data, b, "train", "fast") for b in cfg.benchmarks}

    def answers(mode: str):  # the train answers a derived generation budget reads (detailed: the chains of thought)
        return lambda: [s for b in cfg.benchmarks for s in read_split(data, b, "train", mode)]

    references = {
        m: resolve_reference(m, common.models_dir, params.tracking.uri) for m in cfg.models if is_registry_uri(m)
    }
    folders = {
        m: references[m].path if m in references else resolve_model(m, common.models_dir)[1] for m in cfg.models
    }
    # a folder's name is its entry in evaluate.models (sft, grpo/p3, models:/X@champion, or a path as given)
    modes = model_modes(params, folders)  # a mismatched mode is refused here, before any model loads
    results: dict[str, dict[str, dict]] = {}
    runtime: list[dict] = []
    # the GRPO and reward params of the models it scores: MLflow's compare view lines sweep points up by them
    logged = {"evaluate": to_dict(cfg), "common": to_dict(common), "grpo": to_dict(params.grpo)}
    logged["rewards"] = to_dict(params.rewards)
    # registry references: the version each alias names now is recorded on the run (p3.scored/<name>)
    scored = {f"p3.scored/{r.name}": str(r.version) for r in references.values()}
    # Nothing is written until every policy is scored: a failed run leaves the last good files (DVC removed its
    # cached outputs before the run, `dvc checkout` brings them back; the headline metrics.json stays untouched).
    pending: list[tuple[str, str, dict, list]] = []
    with start_run(params.tracking, "evaluate", logged, scored) as tracker:
        for name, folder in folders.items():
            trained_as = references[name].model if name in references else name  # the inputs it answers
            policy = None
            for k, mode in enumerate(modes[name]):
                entry = scored_entry(name, modes[name], mode)
                t0 = time.perf_counter()
                if policy is None:
                    policy = make_policy(trained_as, folder, params, train, answers=answers(mode), mode=mode)
                results[entry] = {}
                if hasattr(policy, "cfg"):  # a model: the generation budget of this mode
                    policy.cfg = generation_config(cfg.generation, folder, answers(mode), mode)
                    results[entry]["max_new_tokens"] = policy.cfg.max_new_tokens
                    runtime.append({"model": name, "mode": mode})
                history, _ = prompt_inputs(trained_as, params)
                where = report_folder(entry)
                for bench, samples in tests.items():
                    generations = answer(policy, samples, mode, history, f"{entry} {bench}")
                    occupancy = data / "p3" / "nuscenes" / "occupancy.parquet"
                    metrics, rows = score_benchmark(bench, samples, generations, policy.perceives, occupancy, cases)
                    pending.append((where, bench, metrics, rows))
                    prefix = where.replace("@", ":")  # MLflow metric names allow no "@"
                    tracker.log_metrics({f"{prefix}/{bench}/{k}": v for k, v in metrics.items() if not math.isnan(v)})
                    results[entry][bench] = json_safe(metrics)
                    if hasattr(policy, "cfg"):
                        runtime[-1][bench] = results[entry][bench]
                results[entry]["seconds"] = time.perf_counter() - t0
        publish_predictions(out_root, pending)
        for where, bench, metrics, _ in pending:
            write_metrics(out_root / where / bench / "metrics.json", json_safe(metrics))
        # every sub-metric: a cached output; timings beside it (not hashed by DVC); the headline: DVC's metric, last
        write_metrics(out_root / "all_metrics.json", results, timings_path=out_root / "timings.json")
        (out_root / "runtime.md").write_text(runtime_markdown(runtime, cfg.benchmarks, cfg.generation.backend))
        tracker.log_artifact(out_root / "all_metrics.json")
        tracker.log_artifact(out_root / "timings.json")
        tracker.log_artifact(out_root / "runtime.md")
        write_metrics(out_root / "metrics.json", headline(results))
    return flatten(results)


def publish_predictions(out_root: Path, pending: list[tuple[str, str, dict, list]]) -> None:
    """Every policy's answers and per-sample scores as one folder, ``out_root/predictions``, swapped in whole: it
    is built beside it and renamed, so the folder is this run's or the last one's, never a mix (a partial folder
    would also make ``dvc checkout`` refuse to restore it without ``--force``)."""
    for stale in out_root.glob(".predictions.tmp-*"):  # a killed run's unfinished folder
        shutil.rmtree(stale, ignore_errors=True)
    staging = out_root / f".predictions.tmp-{os.getpid()}"
    try:
        (staging / "predictions").mkdir(parents=True)
        for where, bench, _, rows in pending:
            write_table(pa.Table.from_pylist(rows), staging / predictions_path(Path(), where, bench))
        final = out_root / "predictions"
        shutil.rmtree(final, ignore_errors=True)
        os.replace(staging / "predictions", final)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


if __name__ == "__main__":
    main(load_params())
