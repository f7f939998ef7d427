"""Score a policy's answers on a benchmark's test split: parse, fall back, and compute the published metrics.

Per sample (one row of ``predictions.parquet``, :func:`score_answer`): the raw answer, whether it parsed
(``answer.parse`` with the benchmark's waypoint count) and why not, the trajectory scored, whether it is the
fallback, whether it reasons (``thinks``: a think section holds text; None when it did not parse), the perception
and prediction scores (the rewards' detection terms, ``metrics.scores``), latency and generated tokens.
``think_fraction`` is the share of the parsed answers that reason: 0 for a fast model, 1 for a detailed one, the
scenes an adaptive model chose to reason on (docs/thinking-modes.md).

Unparsable answers (documented fallback): they count in ``unparsable_rate``, score 0 for perception and
prediction, and are planned by the constant-velocity baseline (:func:`baselines.constant_velocity`) for L2,
collision and PDMS, so every sample is scored and numbers stay comparable across models; a model that never
parses scores exactly like the constant-velocity baseline on planning.

Benchmark metrics:

* nuScenes: L2 (m) and collision rate (%) at 1 / 2 / 3 s and their average, in both the ST-P3 and the UniAD
  conventions (``metrics.nuscenes`` on ``occupancy.parquet`` rasterised per convention), every sample scored with
  its invalid future steps masked (docs/metrics.md).
* NAVSIM: PDMS (v1) with NC, DAC, DDC, EP, TTC, C, and EPDMS (v2) with every sub-metric and EC, with the human
  penalty filter off and on (``metrics.pdms``), one trajectory per metric case.

These functions are the one scoring path: the evaluate stage calls them on its generations, ``autodrive-p3 score``
on a predictions file (:mod:`autodrive_p3.evaluation.predictions`), so the two give the same numbers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from autodrive_p3.answer import parse
from autodrive_p3.data.occupancy import read_occupancy
from autodrive_p3.evaluation.baselines import constant_velocity
from autodrive_p3.metrics.metric_case import read_cases_folder  # noqa: F401  (stages import it from here)
from autodrive_p3.metrics.nuscenes import open_loop_metrics
from autodrive_p3.metrics.occupancy import rasterize
from autodrive_p3.metrics.open_loop import CONVENTIONS, Convention
from autodrive_p3.metrics.scores import perception_score, prediction_score
from autodrive_p3.policy.generate import Generation
from autodrive_p3.types import HORIZON, Sample


def score_answer(sample: Sample, text: str) -> dict[str, Any]:
    """The scores of one raw answer: parse (or the constant-velocity fallback), plan, perception, prediction."""
    a = parse(text, n_waypoints=HORIZON[sample.source])
    gt_boxes = [o.bbox_2d for o in sample.key_objects]
    if a.ok:
        plan = [list(p) for p in a.planning]
        perc = perception_score([o.bbox_2d for o in a.perception], gt_boxes)
        pred = prediction_score(
            [o.bbox_2d for o in a.prediction],
            [o.action for o in a.prediction],
            gt_boxes,
            [o.action for o in sample.key_objects],
        )
    else:
        plan, perc, pred = constant_velocity(sample), 0.0, 0.0
    return {
        "parsed": bool(a.ok),
        "failure": "" if a.ok else a.reason,
        "fallback": not a.ok,
        "thinks": (not a.is_fast) if a.ok else None,
        "planning": plan,
        "perception": perc,
        "prediction": pred,
        "l2_mean": float(np.linalg.norm(np.asarray(plan)[:, :2] - np.asarray(sample.future), axis=-1).mean()),
    }


def score_answers(samples: list[Sample], generations: list[Generation], perceives: bool) -> list[dict[str, Any]]:
    """One row per sample (input order); ``perceives=False`` leaves perception / prediction as NaN."""
    if [g.sample_id for g in generations] != [s.sample_id for s in samples]:
        raise ValueError("generations do not answer the samples in order")
    rows = []
    for s, g in zip(samples, generations, strict=True):
        row = {"sample_id": s.sample_id, "source": s.source, "text": g.text, **score_answer(s, g.text)}
        if not perceives:
            row["perception"] = row["prediction"] = math.nan
        rows.append({**row, "latency_s": g.latency_s, "new_tokens": g.new_tokens})
    return rows


def answer_summary(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Sample count, parse rate, perception / prediction means (NaN rows, trajectory-only answers, left out) and the
    think fraction of the parsed answers (left out when none parsed)."""
    n = len(rows)
    out = {"n": float(n), "unparsable_rate": sum(not r["parsed"] for r in rows) / n}
    choices = [r["thinks"] for r in rows if r["thinks"] is not None]
    if choices:
        out["think_fraction"] = sum(choices) / len(choices)
    for key in ("perception", "prediction"):
        vals = [r[key] for r in rows if not math.isnan(r[key])]
        if vals:
            out[key] = float(np.mean(vals))
    return out


def summary(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Benchmark-independent figures: parse rate, perception / prediction means, latency and throughput."""
    lat = np.array([r["latency_s"] for r in rows])
    answers = answer_summary(rows)
    out = {
        "n": answers.pop("n"),
        "unparsable_rate": answers.pop("unparsable_rate"),
        "latency_mean_s": float(lat.mean()),
        "latency_p90_s": float(np.quantile(lat, 0.9)),
        "hz": float(1.0 / lat.mean()) if lat.mean() > 0 else math.inf,
        "new_tokens_mean": float(np.mean([r["new_tokens"] for r in rows])),
    }
    return {**out, **answers}


def load_occupancy(
    path: str | Path, metric_refs: Sequence[str], convention: Convention
) -> tuple[np.ndarray, np.ndarray]:
    """Occupancy bool (N, 6, 200, 200) and valid mask bool (N, 6) for ``metric_refs`` (in that order)."""
    records = {rec["metric_ref"]: rec for rec in read_occupancy(path)}
    absent = [m for m in metric_refs if m not in records]
    if absent:
        raise KeyError(f"{path}: no occupancy record for metric_ref {absent[0]!r} ({len(absent)} missing)")
    return rasterize([records[m] for m in metric_refs], convention)


def nuscenes_metrics(rows: list[dict[str, Any]], samples: list[Sample], occupancy: str | Path) -> dict[str, float]:
    """L2 and collision (percent) at 1/2/3 s + average, ``stp3/...`` and ``uniad/...`` keys."""
    pred = np.array([np.asarray(r["planning"])[:, :2] for r in rows])
    gt = np.array([s.future for s in samples])
    refs = [s.metric_ref for s in samples]
    out: dict[str, float] = {}
    for convention in CONVENTIONS:
        occ, valid = load_occupancy(occupancy, refs, convention)
        out.update(open_loop_metrics(pred, gt, occ, valid, convention))
        del occ  # (N, 6, 200, 200) per convention: one at a time
    return out


def navsim_metrics(
    rows: list[dict[str, Any]], samples: list[Sample], cases: Mapping[str, dict]
) -> tuple[dict[str, float], list[dict[str, float]]]:
    """PDMS v1 and EPDMS v2 (human filter off / on) with sub-metrics; also the per-sample v1 / v2 scores."""
    from autodrive_p3.metrics.pdms import aggregate, score_dataset
    from autodrive_p3.rewards.functions import answer_to_navsim_poses

    missing = [s.metric_ref for s in samples if s.metric_ref not in cases]
    if missing:
        raise KeyError(f"no metric case for metric_ref {missing[0]!r} ({len(missing)} NAVSIM samples without one)")
    poses = {s.metric_ref: answer_to_navsim_poses(r["planning"]) for s, r in zip(samples, rows, strict=True)}
    chosen = [cases[s.metric_ref] for s in samples]
    out: dict[str, float] = {}
    per: dict[str, dict[str, float]] = {s.metric_ref: {} for s in samples}
    for name, version, hpf in (("pdms_v1", "v1", False), ("epdms_v2", "v2", False), ("epdms_v2_hpf", "v2", True)):
        scored = score_dataset(chosen, poses, version=version, human_penalty_filter=hpf)
        for k, v in aggregate(scored).items():
            if k != "n":
                out[f"{name}/{k}"] = v
        out[name] = out.pop(f"{name}/score")
        for row in scored:
            per[row["token"]][name] = float(row["score"])
    return out, [per[s.metric_ref] for s in samples]
