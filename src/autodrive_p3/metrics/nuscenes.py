"""Score nuScenes predictions from files: L2 / collision in both conventions (+ detection scores from raw text).

What ``autodrive-p3 score nuscenes`` runs. Inputs:

* **predictions** (``.jsonl``: one JSON object per line, or ``.parquet``): one record per sample with
  ``sample_id`` (str) and either ``trajectory`` (``[[x, y], ...]`` 6 waypoints in the answer frame = the current
  LIDAR_TOP frame, metres; null = no answer) or ``completion`` (the model's raw six-tag text, parsed with
  :func:`autodrive_p3.policy.parse.parse`). If both are present, ``trajectory`` wins for the planning metrics.
  Records with a ``completion`` also get the perception / prediction scores (the rewards' terms, averaged over
  those records; unparsable text scores 0).
* **samples**: the P3 samples Parquet (``data/p3/nuscenes/samples.parquet``); GT = ``future``, the occupancy
  record = ``metric_ref``.
* **occupancy**: ``occupancy.parquet`` (default: next to the samples file), rasterised per convention.

A missing or unparsable answer is counted (``n_unparsable``) and scored with the fallback trajectory *hold
position* (6 x [0, 0]), so every sample stays in the denominators and numbers remain comparable across models.

Protocol sample sets (metrics.md §1.5): ``uniad`` evaluates every predicted sample with the occupancy's ``valid``
mask (invalid steps add 0 to L2 and never collide); ``stp3`` evaluates the samples whose 6 future steps are all
valid (ST-P3 additionally requires 2 past key frames, which the data build already guarantees: it keeps key
frames with 3 s of history).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from autodrive_p3.data.store import read_samples
from autodrive_p3.metrics.occupancy import load_occupancy
from autodrive_p3.metrics.open_loop import N_STEPS, evaluate, trajectory_problem
from autodrive_p3.policy.parse import parse
from autodrive_p3.rewards.scores import perception_score, prediction_score

FALLBACK = np.zeros((N_STEPS, 2))  # hold position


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
        if "trajectory" not in rec and "completion" not in rec:
            raise ValueError(f"{loc}: expected a 'trajectory' or a 'completion' field")
    return records


def _trajectory(rec: dict[str, Any]) -> np.ndarray | None:
    traj = rec.get("trajectory")
    if traj is None and rec.get("completion") is not None:
        answer = parse(rec["completion"], N_STEPS)
        traj = answer.planning if answer.ok else None
    if traj is None:
        return None
    a = np.asarray(traj, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] != N_STEPS or a.shape[1] < 2 or trajectory_problem(a[:, :2]):
        return None  # unparsable, non-finite or absurd: scored as the fallback and counted
    return a[:, :2]


def score_nuscenes(
    predictions: str | Path, samples: str | Path, occupancy: str | Path | None = None
) -> dict[str, Any]:
    """The metrics dict (JSON-ready) of a predictions file against the samples and their collision GT."""
    samples = Path(samples)
    occupancy = Path(occupancy) if occupancy is not None else samples.with_name("occupancy.parquet")
    records = read_predictions(predictions)
    by_id = {s.sample_id: s for s in read_samples(samples)}
    seen: set[str] = set()
    for rec in records:
        sid = rec["sample_id"]
        if sid not in by_id:
            raise KeyError(f"{predictions}: sample_id {sid!r} is not in {samples}")
        if sid in seen:
            raise ValueError(f"{predictions}: sample_id {sid!r} predicted twice")
        if by_id[sid].source != "nuscenes":
            raise ValueError(f"{samples}: sample {sid!r} is a {by_id[sid].source} sample, not nuscenes")
        seen.add(sid)
    if not records:
        raise ValueError(f"{predictions}: no predictions")
    chosen = [by_id[r["sample_id"]] for r in records]
    trajs = [_trajectory(r) for r in records]
    pred = np.stack([FALLBACK if t is None else t for t in trajs])
    gt = np.asarray([s.future for s in chosen], dtype=np.float64)
    refs = [s.metric_ref for s in chosen]
    out: dict[str, Any] = {
        "n_predictions": len(records),
        "n_unparsable": sum(t is None for t in trajs),
    }
    out["unparsable_rate"] = out["n_unparsable"] / len(records)
    for convention in ("stp3", "uniad"):
        occ, valid = load_occupancy(occupancy, refs, convention)
        if convention == "stp3":
            keep = valid.all(axis=1)
            if not keep.any():
                raise ValueError(f"{occupancy}: no predicted sample has all {N_STEPS} future steps valid (ST-P3)")
            result = evaluate(pred[keep], gt[keep], occ[keep], convention="stp3")
        else:
            result = evaluate(pred, gt, occ, mask=valid, convention="uniad")
        out[convention] = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in result.items()}
        del occ
    # Detection scores (the perception / prediction rewards' terms), over the records that carry raw text.
    with_text = [(r["completion"], s) for r, s in zip(records, chosen, strict=True) if r.get("completion") is not None]
    if with_text:
        perc, pred_scores = [], []
        for text, s in with_text:
            a = parse(text, N_STEPS)
            if not a.ok:
                perc.append(0.0)
                pred_scores.append(0.0)
                continue
            gt_boxes = [k.bbox_2d for k in s.key_objects]
            perc.append(perception_score([o.bbox_2d for o in a.perception], gt_boxes))
            pred_scores.append(
                prediction_score(
                    [o.bbox_2d for o in a.prediction],
                    [o.action for o in a.prediction],
                    gt_boxes,
                    [k.action for k in s.key_objects],
                )
            )
        out["n_completions"] = len(with_text)
        out["perception_score"] = float(np.mean(perc))
        out["prediction_score"] = float(np.mean(pred_scores))
    return out
