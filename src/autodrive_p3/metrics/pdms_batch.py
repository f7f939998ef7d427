"""Score trajectories against metric cases, in parallel (``autodrive-p3 score navsim``).

Trajectories file: one JSON object per line, ``{"token": <metric case token>, "poses": [[x, y, heading] x 8], ...}``
(relative to the rear axle at t0, 0.5 s apart); any other keys (``id``, ``sample_id``, ``rollout``...) are copied to
the output line. Several lines may share a token (e.g. GRPO rollouts): each is scored against the reference alone.
Output: one JSON line per input trajectory, in input order: the copied keys, ``token`` and the version's scores.

With ``extended_comfort`` (v2, one trajectory per token): frames of one log within 0.55 s get ``ec`` and a score
that includes it (navsim's one-stage aggregation); the others get ``ec`` = NaN (written as null).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from tqdm import tqdm

from autodrive_p3.metrics import pdms
from autodrive_p3.metrics.metric_case import read_cases, read_cases_folder
from autodrive_p3.metrics.pdms_pool import PdmsPool


def read_trajectories(path: str | Path) -> list[dict]:
    """Read the trajectories JSONL; errors name the file, the line and the field."""
    path = Path(path)
    out = []
    with path.open() as fh:
        for lineno, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as e:
                raise ValueError(f"{path}:{lineno}: not JSON ({e})") from None
            if not isinstance(rec, dict) or not isinstance(rec.get("token"), str):
                raise ValueError(f"{path}:{lineno}: token: expected a string")
            poses = np.asarray(rec.get("poses"), dtype=np.float64) if isinstance(rec.get("poses"), list) else None
            if poses is None or poses.shape != (8, 3) or not np.isfinite(poses).all():
                raise ValueError(f"{path}:{lineno}: poses: expected 8 x [x, y, heading] finite numbers")
            out.append(rec)
    return out


def load_cases(cases_path: str | Path) -> dict[str, dict]:
    """``token -> case`` from a metric-case JSONL file or a folder of them, every case validated."""
    if Path(cases_path).is_dir():
        return read_cases_folder(cases_path)
    return {c["token"]: c for c in read_cases(cases_path)}


def _score_group(_context: dict, task: tuple[dict, list[int], list, str, bool]) -> tuple[list[int], list, np.ndarray]:
    # a task carries its own case: each case is sent to one worker, once
    case, lines, poses, version, hpf = task
    rows, states = pdms.score_batch(case, np.asarray(poses, dtype=np.float64), version, hpf)
    return lines, rows, states


def score_files(
    cases_path: str | Path,
    trajectories_path: str | Path,
    version: pdms.Version = "v1",
    human_penalty_filter: bool = False,
    workers: int = 1,
    extended_comfort: bool = False,
    progress: bool = True,
) -> list[dict]:
    """Score every trajectory line; returns the output rows in input order."""
    trajectories = read_trajectories(trajectories_path)
    return score_trajectories(
        cases_path, trajectories, version, human_penalty_filter, workers, extended_comfort, progress, trajectories_path
    )


def score_trajectories(
    cases_path: str | Path,
    trajectories: list[dict],
    version: pdms.Version = "v1",
    human_penalty_filter: bool = False,
    workers: int = 1,
    extended_comfort: bool = False,
    progress: bool = True,
    trajectories_path: str | Path = "trajectories",
) -> list[dict]:
    """Score trajectory records (``token``, ``poses`` 8 x 3, any other keys copied); rows in input order.

    ``cases_path`` is a metric-case JSONL file or a folder of them (the evaluate stage's ``evaluate.navsim_cases``).
    """
    if extended_comfort and version != "v2":
        raise ValueError("extended comfort exists in navsim v2 only (use version v2)")
    cases = load_cases(cases_path)  # validates every case up front
    groups: dict[str, list[int]] = {}
    for i, rec in enumerate(trajectories):
        if rec["token"] not in cases:
            raise ValueError(f"{trajectories_path}:{i + 1}: token {rec['token']!r} is not in {cases_path}")
        groups.setdefault(rec["token"], []).append(i)
    if extended_comfort and any(len(v) > 1 for v in groups.values()):
        raise ValueError("extended comfort needs exactly one trajectory per token")
    tasks = [
        (cases[tok], idx, [trajectories[i]["poses"] for i in idx], version, human_penalty_filter)
        for tok, idx in groups.items()
    ]
    rows: list[dict | None] = [None] * len(trajectories)
    states: dict[str, np.ndarray] = {}
    pool = PdmsPool(workers) if workers > 1 else None
    try:
        results = pool.map(_score_group, tasks) if pool else (_score_group({}, t) for t in tasks)
        with tqdm(total=len(trajectories), disable=not progress, desc=f"PDMS {version}", unit="traj") as bar:
            for lines, scored, st in results:
                for j, (i, row) in enumerate(zip(lines, scored, strict=True)):
                    rec = trajectories[i]
                    rows[i] = {**{k: v for k, v in rec.items() if k != "poses"}, **row}
                    if extended_comfort:
                        states[rec["token"]] = st[j]
                bar.update(len(lines))
    finally:
        if pool is not None:
            pool.close()
    if extended_comfort:
        pdms.add_extended_comfort(rows, states, pdms.previous_frames(cases.values()))
    return rows  # type: ignore[return-value]


def to_json_line(row: dict) -> str:
    """One output line; NaN (no previous frame) is written as null."""
    return json.dumps({k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()})
