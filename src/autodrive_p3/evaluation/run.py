"""One policy answers one benchmark's samples and is scored: the evaluate stage's loop body, and
``autodrive-p3 evaluate MODEL``.

A policy is a model folder (answered by the ``hf`` backend in process, or ``openai``: a vLLM server of that
folder) or a baseline (:data:`~autodrive_p3.evaluation.baselines.BASELINES`). :func:`score_benchmark` is the one
scoring path of both callers (``scoring.score_answers`` + ``summary`` + the benchmark's metrics), so the command
and the stage give the same numbers on the same inputs and generations.

``MODEL`` on the command line is resolved by :func:`resolve_model`, the one place that maps a name to a folder:
a baseline name, a folder (a path, or a name under ``common.models_dir`` such as ``sft`` or ``grpo/p3``), or a
registry reference ``models:/<name>@<alias>``.

Example:
    >>> resolve_model("gt", "models")
    ('gt', None)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa

from autodrive_p3.answer import answer_mode
from autodrive_p3.config import GenerationConfig, Params
from autodrive_p3.data.store import read_samples, write_table
from autodrive_p3.evaluation.baselines import BASELINES, BaselinePolicy, EgoMLP
from autodrive_p3.evaluation.scoring import (
    navsim_metrics,
    nuscenes_metrics,
    read_cases_folder,
    score_answers,
    summary,
)
from autodrive_p3.policy.budget import resolve_budget
from autodrive_p3.policy.generate import Generation
from autodrive_p3.tracking import write_metrics
from autodrive_p3.types import Sample

REGISTRY_PREFIX = "models:/"


def resolve_model(model: str, models_dir: str | Path, tracking_uri: str | None = None) -> tuple[str, Path | None]:
    """``(name, folder)`` of a MODEL argument: ``(baseline, None)`` or a model folder and its name.

    The name is the folder relative to ``models_dir`` when it lies there (``grpo/no_history``: the GRPO variant
    whose prompts it answers), else the path as given. A registry reference ``models:/<name>@<alias>`` (or
    ``/<version>``) is downloaded once from the tracking store (:func:`autodrive_p3.registry.resolve_model`) and
    named after the model it was registered from.
    """
    if model in BASELINES:
        return model, None
    if model.startswith(REGISTRY_PREFIX):
        if tracking_uri is None:
            raise ValueError(f"{model}: a registry reference needs the tracking store (tracking.uri)")
        from autodrive_p3.registry import resolve_model as resolve_reference

        ref = resolve_reference(model, models_dir, tracking_uri)
        return ref.model, ref.path
    for folder in (Path(model), Path(models_dir) / model):
        if (folder / "skipped.json").is_file():  # a distill@<mode> not in distill.modes, adaptive.train false
            import json

            reason = json.loads((folder / "skipped.json").read_text()).get("reason", "not trained")
            raise FileNotFoundError(f"{model}: no model in {folder}/ ({reason}): remove it from evaluate.models")
        if (folder / "config.json").is_file():
            try:
                return folder.resolve().relative_to(Path(models_dir).resolve()).as_posix(), folder
            except ValueError:
                return model, folder
    raise FileNotFoundError(
        f"{model}: not a model folder (no config.json there nor under {models_dir}/) and not a baseline "
        f"({', '.join(BASELINES)})"
    )


def prompt_inputs(name: str, params: Params) -> tuple[bool, bool]:
    """(history, video) of the prompts ``name`` was trained on: a GRPO variant's, else the full prompt.

    The no_history and image_only ablations are scored on the input they were trained with (paper Table 5).
    """
    variant = name.removeprefix("grpo/")
    if name.startswith("grpo/") and variant in params.grpo.variants:
        v = params.grpo.resolve(variant)
        return v.history, v.video
    return True, True


def generation_config(
    cfg: GenerationConfig, folder: Path, train: Callable[[], list[Sample]], mode: str
) -> GenerationConfig:
    """``cfg`` with ``max_new_tokens: 0`` resolved from the ``train()`` answers in ``folder``'s tokenizer (read
    only then: detailed mode reads the chains of thought)."""
    if cfg.max_new_tokens > 0:
        return cfg
    from transformers import AutoTokenizer

    budget = resolve_budget(0, AutoTokenizer.from_pretrained(folder), train(), mode)
    return dataclasses.replace(cfg, max_new_tokens=budget)


def make_policy(
    name: str,
    folder: Path | None,
    params: Params,
    train: Mapping[str, list[Sample]],
    answers: Callable[[], list[Sample]] | None = None,
    generation: GenerationConfig | None = None,
    root: str | Path = ".",
    mode: str | None = None,
):
    """The policy behind ``generate(samples, mode, progress=None) -> [Generation]``.

    ``train``: benchmark -> its train samples (``ego_mlp`` is fitted on each). ``answers``: the train samples in
    ``mode`` a model's derived generation budget reads (default: every ``train`` sample). ``generation``: default
    ``evaluate.generation``. ``root``: where sample frame paths are relative to. ``mode``: the thinking mode whose
    budget is derived (default: the first of ``evaluate.modes``).
    """
    from autodrive_p3.policy.generate import make_backend

    cfg = params.evaluate
    if name == "ego_mlp":
        mlps = {}
        for bench, samples in train.items():
            mlps[bench] = EgoMLP(cfg.ego_mlp.hidden, cfg.ego_mlp.epochs, cfg.ego_mlp.lr, params.common.seed)
            mlps[bench].fit(samples)
        return BaselinePolicy(name, mlps)
    if name in BASELINES:
        return BaselinePolicy(name)
    if answers is None:
        answers = lambda: [s for samples in train.values() for s in samples]  # noqa: E731
    gen = generation_config(generation or cfg.generation, folder, answers, mode or cfg.modes[0])
    return make_backend(gen, folder, root, image_only=not prompt_inputs(name, params)[1])


def score_benchmark(
    bench: str,
    samples: list[Sample],
    generations: list[Generation],
    perceives: bool,
    occupancy: str | Path | None,
    cases: Mapping[str, dict],
) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """(metrics, predictions rows) of one policy's answers on one benchmark, by the evaluate stage's rules.

    nuScenes needs ``occupancy`` (its ``occupancy.parquet``), NAVSIM ``cases`` (metric_ref -> metric case); the
    NAVSIM rows get each sample's ``pdms_v1`` / ``epdms_v2`` / ``epdms_v2_hpf``.
    """
    rows = score_answers(samples, generations, perceives)
    metrics = summary(rows)
    if bench == "nuscenes":
        metrics.update(nuscenes_metrics(rows, samples, occupancy))
    else:
        bench_metrics, per_sample = navsim_metrics(rows, samples, cases)
        metrics.update(bench_metrics)
        for r, p in zip(rows, per_sample, strict=True):
            r.update(p)
    return metrics, rows


def predictions_path(evaluate_dir: str | Path, model: str, benchmark: str) -> Path:
    """Where the evaluate stage keeps a model's answers and per-sample scores: one folder, one DVC output."""
    return Path(evaluate_dir) / "predictions" / model / f"{benchmark}.parquet"


def json_safe(d: dict) -> dict:
    """NaN (a trajectory-only policy's perception) as null, so the file is valid JSON."""
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}


def write_results(folder: str | Path, metrics: dict[str, float], rows: list[dict[str, Any]], predictions: Path):
    """``folder/metrics.json`` and the predictions Parquet ``predictions`` (both atomic)."""
    write_metrics(Path(folder) / "metrics.json", json_safe(metrics))
    write_table(pa.Table.from_pylist(rows), predictions)


def answer(policy, samples: list[Sample], mode: str, history: bool, desc: str) -> list[Generation]:
    """``policy``'s answers to ``samples`` (their history left out when ``history`` is False), with a progress
    bar (quiet under CI or without a terminal)."""
    from autodrive_p3.progress import bar

    shown = samples if history else [s.without_history() for s in samples]
    with bar(desc, len(shown), "answer") as b:
        return policy.generate(shown, mode, progress=b.update)


def evaluate_model(
    model: str,
    benchmark: str,
    samples_path: str | Path,
    out: str | Path,
    params: Params,
    occupancy: str | Path | None = None,
    cases: str | Path | None = None,
    split: str = "test",
    max_samples: int = 0,
    generation: GenerationConfig | None = None,
    root: str | Path = ".",
    mode: str | None = None,
) -> dict[str, Any]:
    """Answer and score ``split`` of a samples file with one MODEL; writes ``out/{metrics.json,predictions.parquet}``.

    ``mode``: the thinking mode (default: the one the model folder records, else the first of ``evaluate.modes``);
    a mode the folder was not trained in is refused, naming ``--mode``.

    ``occupancy`` (nuScenes) defaults to the ``occupancy.parquet`` beside the samples; ``cases`` (NAVSIM) to
    ``common.data_dir / evaluate.navsim_cases``. ``ego_mlp`` is fitted on the file's train split; a model's derived
    generation budget (``max_new_tokens: 0``) reads the same train split (detailed mode: of the ``cot.parquet``
    beside it). The stage derives it over both benchmarks' train splits: to repeat a stage run exactly, give the
    ``max_new_tokens`` its ``reports/evaluate/metrics.json`` records. Returns the metrics (JSON-ready).
    """
    if benchmark not in ("nuscenes", "navsim"):
        raise ValueError(f"--benchmark must be nuscenes or navsim, got {benchmark!r}")
    samples_path = Path(samples_path)
    every = read_samples(samples_path)
    other = next((s for s in every if s.source != benchmark), None)
    if other is not None:
        raise ValueError(f"{samples_path}: sample {other.sample_id!r} is a {other.source} sample, not {benchmark}")
    tests = [s for s in every if s.split == split]
    tests = tests[:max_samples] if max_samples > 0 else tests
    if not tests:
        raise ValueError(f"{samples_path}: no samples of split {split!r}")
    name, folder = resolve_model(model, params.common.models_dir, params.tracking.uri)
    train = {benchmark: [s for s in every if s.split == "train"]}
    if name == "ego_mlp" and not train[benchmark]:
        raise ValueError(f"{samples_path}: no train samples to fit ego_mlp on")
    if folder is None:
        mode = mode or params.evaluate.modes[0]
    else:
        from autodrive_p3.policy.trained_mode import resolve_mode

        mode = resolve_mode(folder, mode or "auto", "--mode", default=params.evaluate.modes[0])
    answers = None  # fast mode: the train split's labels
    if answer_mode(mode) == "detailed":  # the chains of thought beside the samples (the cot stage's file)
        answers = lambda: [s for s in read_samples(samples_path.with_name("cot.parquet")) if s.split == "train"]  # noqa: E731
    policy = make_policy(name, folder, params, train, answers, generation, root, mode=mode)
    generations = answer(policy, tests, mode, prompt_inputs(name, params)[0], f"{name} {benchmark}")
    if benchmark == "nuscenes":
        occupancy = Path(occupancy) if occupancy is not None else samples_path.with_name("occupancy.parquet")
        loaded: Mapping[str, dict] = {}
    else:
        loaded = read_cases_folder(cases or Path(params.common.data_dir) / params.evaluate.navsim_cases)
    metrics, rows = score_benchmark(benchmark, tests, generations, policy.perceives, occupancy, loaded)
    if hasattr(policy, "cfg"):  # a model: the generation budget it ran with
        metrics["max_new_tokens"] = float(policy.cfg.max_new_tokens)
    out = Path(out)
    write_results(out, metrics, rows, out / "predictions.parquet")
    return json_safe(metrics)
