"""Score a predictions file by the evaluate stage's rules (``autodrive-p3 score nuscenes | navsim``).

A predictions file is the evaluate stage's own ``reports/evaluate/predictions/<model>/<benchmark>.parquet`` (or the
``predictions.parquet`` of ``autodrive-p3 evaluate``), or any
``.jsonl`` (one JSON object per line) / ``.parquet`` with one record per sample:

* ``sample_id`` (str, required): a sample of the samples Parquet (its ``future``, key objects and ``metric_ref``);
* ``text`` (the raw six-tag answer; ``completion`` is read as the same field): scored exactly as the stage scores
  a generation (:func:`autodrive_p3.evaluation.scoring.score_answer`: parse, or plan by constant velocity);
* ``planning`` (answer-frame waypoints; ``trajectory`` is read as the same field): the plan of a record without
  ``text``. Null or malformed (wrong count, non-finite) counts as unparsable and is planned by constant velocity.

A record whose ``perception`` field is present and null / NaN comes from a trajectory-only policy (the stage's
``perceives=False``): like the stage, it is left out of the perception / prediction means.

Example:
    >>> rec = {"sample_id": "a", "planning": [[0.0, 1.0]] * 6}
    >>> _field(rec, PLAN_FIELDS)
    [[0.0, 1.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0]]
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from autodrive_p3.data.store import read_samples
from autodrive_p3.evaluation.baselines import constant_velocity
from autodrive_p3.evaluation.scoring import answer_summary, nuscenes_metrics, score_answer
from autodrive_p3.rewards.functions import answer_to_navsim_poses
from autodrive_p3.types import HORIZON, Sample

TEXT_FIELDS = ("text", "completion")
PLAN_FIELDS = ("planning", "trajectory")


def _field(rec: dict[str, Any], names: tuple[str, ...]) -> Any:
    """The first of ``names`` that ``rec`` holds with a value (None if none)."""
    return next((rec[k] for k in names if rec.get(k) is not None), None)


def read_predictions(path: str | Path) -> list[dict[str, Any]]:
    """Prediction records from ``.jsonl`` or ``.parquet``; errors name the file, the line and the field."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: predictions file not found")
    if path.suffix == ".parquet":
        records = pq.read_table(path).to_pylist()
        where = [f"{path}: row {i}" for i in range(len(records))]
    else:
        records, where = [], []
        for lineno, line in enumerate(path.read_text().splitlines(), 1):
            if not line.strip():
                continue
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise ValueError(f"{path}:{lineno}: not valid JSON: {e.msg}") from None
            where.append(f"{path}:{lineno}")
    for rec, loc in zip(records, where, strict=True):
        if not isinstance(rec, dict) or not isinstance(rec.get("sample_id"), str):
            raise ValueError(f"{loc}: expected an object with a string 'sample_id'")
        if not any(k in rec for k in TEXT_FIELDS + PLAN_FIELDS):
            raise ValueError(f"{loc}: expected a 'text' (or 'completion') or a 'planning' (or 'trajectory') field")
    if not records:
        raise ValueError(f"{path}: no predictions")
    return records


def matched_samples(records: list[dict[str, Any]], samples: str | Path, source: str, predictions: Any) -> list[Sample]:
    """The sample of each record (same order); unknown, repeated or other-benchmark ids raise, naming the file."""
    by_id = {s.sample_id: s for s in read_samples(samples)}
    seen: set[str] = set()
    for rec in records:
        sid = rec["sample_id"]
        if sid not in by_id:
            raise KeyError(f"{predictions}: sample_id {sid!r} is not in {samples}")
        if sid in seen:
            raise ValueError(f"{predictions}: sample_id {sid!r} predicted twice")
        if by_id[sid].source != source:
            raise ValueError(f"{samples}: sample {sid!r} is a {by_id[sid].source} sample, not {source}")
        seen.add(sid)
    return [by_id[r["sample_id"]] for r in records]


def _plan_row(sample: Sample, plan: Any) -> dict[str, Any]:
    """The row of a trajectory-only record: its plan if well formed, else the fallback (counted unparsable)."""
    a = None if plan is None else np.asarray(plan, dtype=np.float64)
    ok = (
        a is not None
        and a.ndim == 2
        and a.shape[0] == HORIZON[sample.source]
        and a.shape[1] >= 2
        and bool(np.isfinite(a).all())
    )
    points = a.tolist() if ok else constant_velocity(sample)
    l2 = float(np.linalg.norm(np.asarray(points)[:, :2] - np.asarray(sample.future), axis=-1).mean())
    return {
        "parsed": ok,
        "failure": "" if ok else "bad_trajectory",
        "fallback": not ok,
        "thinks": None,  # no text: no thinking choice
        "planning": points,
        "perception": math.nan,
        "prediction": math.nan,
        "l2_mean": l2,
    }


def score_records(records: list[dict[str, Any]], samples: list[Sample]) -> list[dict[str, Any]]:
    """The stage's rows (``sample_id`` + :func:`score_answer`'s fields) of prediction records."""
    rows = []
    for rec, s in zip(records, samples, strict=True):
        text = _field(rec, TEXT_FIELDS)
        row = _plan_row(s, _field(rec, PLAN_FIELDS)) if text is None else score_answer(s, text)
        perception = rec.get("perception", 0.0)
        if "perception" in rec and (perception is None or math.isnan(perception)):
            row["perception"] = row["prediction"] = math.nan  # a trajectory-only policy, as the stage scored it
        rows.append({"sample_id": s.sample_id, **row})
    return rows


def score_nuscenes(
    predictions: str | Path, samples: str | Path, occupancy: str | Path | None = None
) -> dict[str, float]:
    """The evaluate stage's nuScenes metrics (minus latency) of a predictions file; JSON-ready.

    Keys: ``n``, ``unparsable_rate``, ``perception`` / ``prediction`` (when any record has text) and the
    ``stp3/...``, ``uniad/...`` L2 / collision figures of :func:`autodrive_p3.metrics.nuscenes.open_loop_metrics`.
    ``occupancy`` defaults to the ``occupancy.parquet`` next to the samples file.
    """
    samples = Path(samples)
    occupancy = Path(occupancy) if occupancy is not None else samples.with_name("occupancy.parquet")
    records = read_predictions(predictions)
    chosen = matched_samples(records, samples, "nuscenes", predictions)
    rows = score_records(records, chosen)
    return {**answer_summary(rows), **nuscenes_metrics(rows, chosen, occupancy)}


def navsim_trajectories(predictions: str | Path, samples: str | Path) -> list[dict[str, Any]]:
    """``{"sample_id", "token", "poses"}`` per record for the PDM scorer: the planned answer-frame waypoints (or the
    fallback) as NAVSIM poses (x forward, y left, heading; 8 x 3), ``token`` = the sample's ``metric_ref``."""
    records = read_predictions(predictions)
    chosen = matched_samples(records, samples, "navsim", predictions)
    return [
        {"sample_id": s.sample_id, "token": s.metric_ref, "poses": answer_to_navsim_poses(row["planning"]).tolist()}
        for s, row in zip(chosen, score_records(records, chosen), strict=True)
    ]
