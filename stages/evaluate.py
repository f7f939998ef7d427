"""evaluate: every policy of ``evaluate.models`` answers the test split of every benchmark; answers are scored.

A policy is a model folder under ``models_dir`` (``base``, ``sft``, ...; answered by the ``evaluate.generation``
backend: hf in process, or openai = a vLLM server of that folder) or a baseline (``constant_velocity``,
``ego_mlp`` trained here on the train split, ``gt``). Scoring (``autodrive_p3.evaluation.scoring``): nuScenes L2 /
collision in ST-P3 and UniAD conventions, NAVSIM PDMS v1 and EPDMS v2 (human filter off / on), perception and
prediction scores, unparsable rate (unparsable answers are planned by the constant-velocity fallback), latency.
A GRPO variant's model (``grpo/<variant>``) answers the prompts it was trained on: no history for no_history, the
last frame as one image for image_only.

Reads:  ${common.models_dir}/<model>, ${common.data_dir}/p3/<benchmark>/samples.parquet (test, train for ego_mlp),
        ${common.data_dir}/p3/nuscenes/occupancy.parquet, NAVSIM metric cases (evaluate.navsim_cases)
Writes: reports/evaluate/<model>/<benchmark>/metrics.json, reports/evaluate/metrics.json, and the answers and
        per-sample scores reports/evaluate/predictions/<model>/<benchmark>.parquet (a cached DVC output)
Run:    python -m stages.evaluate
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from autodrive_p3.config import Params, flatten, load_params, to_dict
from autodrive_p3.data.sources import read_split
from autodrive_p3.evaluation.run import (
    answer,
    json_safe,
    make_policy,
    predictions_path,
    prompt_inputs,
    resolve_model,
    score_benchmark,
    write_results,
)
from autodrive_p3.evaluation.scoring import read_cases_folder
from autodrive_p3.tracking import start_run, write_metrics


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

    def answers():  # the train answers a derived generation budget reads (detailed mode: the chains of thought)
        return [s for b in cfg.benchmarks for s in read_split(data, b, "train", cfg.mode)]

    results: dict[str, dict[str, dict]] = {}
    logged = {"evaluate": to_dict(cfg), "common": to_dict(common)}
    with start_run(params.tracking, "evaluate", logged) as tracker:
        for model in cfg.models:
            t0 = time.perf_counter()
            name, folder = resolve_model(model, common.models_dir)
            policy = make_policy(name, folder, params, train, answers=answers)
            results[name] = {}
            if hasattr(policy, "cfg"):  # a model: the generation budget it ran with
                results[name]["max_new_tokens"] = policy.cfg.max_new_tokens
            history, _ = prompt_inputs(name, params)
            for bench, samples in tests.items():
                generations = answer(policy, samples, cfg.mode, history, f"{name} {bench}")
                occupancy = data / "p3" / "nuscenes" / "occupancy.parquet"
                metrics, rows = score_benchmark(bench, samples, generations, policy.perceives, occupancy, cases)
                write_results(out_root / name / bench, metrics, rows, predictions_path(out_root, name, bench))
                tracker.log_metrics({f"{name}/{bench}/{k}": v for k, v in metrics.items() if not math.isnan(v)})
                results[name][bench] = json_safe(metrics)
            results[name]["seconds"] = time.perf_counter() - t0
        write_metrics(out_root / "metrics.json", results)
        tracker.log_artifact(out_root / "metrics.json")
    return flatten(results)


if __name__ == "__main__":
    main(load_params())
