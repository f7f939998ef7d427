"""Statistics of a multi-seed reproduction: per-seed means with confidence intervals, and paired differences.

Inputs are the evaluate stage's own files of each seed's run (``reports/evaluate/metrics.json`` and the per-model
predictions Parquet), so every figure of ``reports/reproduction/`` is computed from the runs, never typed.

* :func:`over_seeds`: ``{"mean", "ci95", "per_seed"}`` of one metric over seeds; the interval is Student's t over
  the seed means (3 seeds: t(0.975, 2) = 4.30, wide on purpose: it is the seed-to-seed spread that a reader
  rerunning the demo would see). One seed: the interval is the point (no spread is measurable).
* :func:`paired_bootstrap`: the mean difference of two policies' per-sample values on the same test samples,
  with a percentile interval from a two-level bootstrap (seeds resampled, then samples within each seed), so the
  interval carries both sources of noise and the pairing cancels the per-sample difficulty.
* :func:`per_sample`: the per-sample value of each reported metric, such that its mean over samples is exactly
  the stage's aggregate (every reported metric is a mean over samples: L2 and collision per step are sums over
  samples / N, PDMS v1 / EPDMS v2 are means of per-case scores).

Example:
    >>> r = over_seeds([1.0, 2.0, 3.0])
    >>> r["mean"], [round(x, 3) for x in r["ci95"]]
    (2.0, [-0.484, 4.484])
    >>> d = paired_bootstrap([[1.0, 2.0, 3.0]], [[0.0, 1.0, 2.0]], n_boot=200)
    >>> d["mean"], d["ci95"]
    (1.0, [1.0, 1.0])
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy import stats

from autodrive_p3.evaluation.baselines import BASELINES

# The metrics summary.json reports, under the keys reports/evaluate/metrics.json uses.
NUSCENES_METRICS = ("stp3/l2_avg", "stp3/collision_avg", "uniad/l2_avg", "uniad/collision_avg")
NAVSIM_METRICS = ("pdms_v1", "epdms_v2")
COMMON_METRICS = ("perception", "prediction", "unparsable_rate")


def over_seeds(values: Sequence[float]) -> dict:
    """Mean, 95 % Student-t interval over seeds and the per-seed values (NaN seeds are kept and make it NaN)."""
    v = [float(x) for x in values]
    if not v:
        raise ValueError("over_seeds: no values")
    arr = np.asarray(v)
    mean = float(arr.mean())
    if len(v) == 1 or np.isnan(arr).any():
        return {"mean": mean, "ci95": [mean, mean], "per_seed": v}
    half = float(stats.t.ppf(0.975, len(v) - 1) * arr.std(ddof=1) / math.sqrt(len(v)))
    return {"mean": mean, "ci95": [mean - half, mean + half], "per_seed": v}


def paired_bootstrap(
    a: Sequence[Sequence[float]], b: Sequence[Sequence[float]], n_boot: int = 10_000, seed: int = 0
) -> dict:
    """Mean of ``a - b`` and its 95 % percentile interval; ``a[s][i]``: seed s, test sample i (paired with b).

    Each replicate draws the seeds with replacement, then the samples of each drawn seed with replacement, and
    takes the mean difference over everything drawn. Seeds may have different sample counts.
    """
    if len(a) != len(b) or not a:
        raise ValueError(f"paired_bootstrap: {len(a)} vs {len(b)} seeds")
    diffs = []
    for s, (xa, xb) in enumerate(zip(a, b, strict=True)):
        da, db = np.asarray(xa, dtype=np.float64), np.asarray(xb, dtype=np.float64)
        if da.shape != db.shape or da.size == 0:
            raise ValueError(f"paired_bootstrap: seed {s}: {da.shape} vs {db.shape} samples")
        diffs.append(da - db)
    mean = float(np.mean(np.concatenate(diffs)))
    rng = np.random.default_rng(seed)
    reps = np.empty(n_boot)
    for k in range(n_boot):
        chosen = rng.integers(0, len(diffs), len(diffs))
        parts = [diffs[s][rng.integers(0, diffs[s].size, diffs[s].size)] for s in chosen]
        reps[k] = np.concatenate(parts).mean()
    lo, hi = np.quantile(reps, [0.025, 0.975])
    return {"mean": mean, "ci95": [float(lo), float(hi)]}


def per_sample_nuscenes(plans: np.ndarray, gt: np.ndarray, occupancy: dict, valid: dict) -> dict[str, np.ndarray]:
    """Per-sample ``stp3/l2_avg``, ``stp3/collision_avg`` (percent), ``uniad/...`` of (N, 6, 2) plans.

    ``occupancy`` / ``valid``: per convention, the (N, 6, 200, 200) raster and (N, 6) mask of
    ``metrics.occupancy.load_occupancy``. Each sample is scored alone by ``metrics.open_loop.evaluate``, whose
    aggregates are sums over samples / N, so the mean of these values is the stage's figure.
    """
    from autodrive_p3.metrics.open_loop import evaluate

    out: dict[str, np.ndarray] = {}
    for convention in ("stp3", "uniad"):
        l2, col = [], []
        for i in range(len(plans)):
            r = evaluate(
                plans[i : i + 1],
                gt[i : i + 1],
                occupancy[convention][i : i + 1],
                valid[convention][i : i + 1],
                convention=convention,
            )
            l2.append(np.mean([r[f"l2_{t}s"] for t in (1, 2, 3)]))
            col.append(100.0 * np.mean([r[f"collision_{t}s"] for t in (1, 2, 3)]))
        out[f"{convention}/l2_avg"] = np.asarray(l2)
        out[f"{convention}/collision_avg"] = np.asarray(col)
    return out


def collect_run(
    reports_dir: str | Path, data_dir: str | Path, models: Sequence[str], split: str = "test"
) -> list[dict]:
    """Per-sample values of every reported metric for ``models``, from one run's evaluate outputs.

    Reads ``<reports_dir>/evaluate/predictions/<model>/<benchmark>.parquet`` (the stage's own answers and scores),
    the test samples and, for nuScenes, ``occupancy.parquet``. One row per (model, benchmark, sample):
    ``model, benchmark, sample_id`` and each metric of :data:`NUSCENES_METRICS` / :data:`NAVSIM_METRICS` /
    :data:`COMMON_METRICS` that applies (``unparsable_rate`` as 0 / 1; perception / prediction NaN for baselines).
    """
    import pyarrow.parquet as pq

    from autodrive_p3.data.sources import read_split
    from autodrive_p3.evaluation.run import predictions_path
    from autodrive_p3.evaluation.scoring import load_occupancy

    rows: list[dict] = []
    for bench in ("nuscenes", "navsim"):
        samples = {s.sample_id: s for s in read_split(data_dir, bench, split, "fast")}
        for model in models:
            path = predictions_path(Path(reports_dir) / "evaluate", model, bench)
            if not path.is_file():
                continue
            pred = pq.read_table(path).to_pylist()
            missing = [r["sample_id"] for r in pred if r["sample_id"] not in samples]
            if missing:
                raise ValueError(f"{path}: sample_id {missing[0]!r} is not in the {bench} {split} split")
            base = [
                {
                    "model": model,
                    "benchmark": bench,
                    "sample_id": r["sample_id"],
                    "unparsable_rate": 0.0 if r["parsed"] else 1.0,
                    "perception": float("nan") if r["perception"] is None else float(r["perception"]),
                    "prediction": float("nan") if r["prediction"] is None else float(r["prediction"]),
                }
                for r in pred
            ]
            if bench == "nuscenes":
                chosen = [samples[r["sample_id"]] for r in pred]
                refs = [s.metric_ref for s in chosen]
                occ_path = Path(data_dir) / "p3" / "nuscenes" / "occupancy.parquet"
                occ, valid = {}, {}
                for convention in ("stp3", "uniad"):
                    occ[convention], valid[convention] = load_occupancy(occ_path, refs, convention)
                plans = np.array([np.asarray(r["planning"], dtype=np.float64)[:, :2] for r in pred])
                gt = np.array([s.future for s in chosen], dtype=np.float64)
                values = per_sample_nuscenes(plans, gt, occ, valid)
                for i, row in enumerate(base):
                    row.update({k: float(v[i]) for k, v in values.items()})
            else:
                for row, r in zip(base, pred, strict=True):
                    row.update({k: float(r[k]) for k in NAVSIM_METRICS})
            rows += base
    return rows


BENCH_METRICS = {"nuscenes": NUSCENES_METRICS + COMMON_METRICS, "navsim": NAVSIM_METRICS + COMMON_METRICS}


def _peak_kl(curves: dict[int, list[dict]]) -> dict[int, float | None]:
    """Per seed, the largest logged KL of a GRPO curve; None where no step logged one (a no-KL run before
    ``grpo.measure_kl``: TRL logs no KL at beta 0), so an unmeasured curve is never read as a KL of 0.

    >>> _peak_kl({0: [{"kl": 0.1}, {"kl": 0.3}], 1: [{"kl": None}], 2: [{"reward": 1.0}]})
    {0: 0.3, 1: None, 2: None}
    """
    out: dict[int, float | None] = {}
    for seed, rows in curves.items():
        vals = [r["kl"] for r in rows if r.get("kl") is not None and r.get("kl") == r.get("kl")]
        out[seed] = max(vals) if vals else None
    return out


def summarize(runs: dict[int, dict[str, dict]], n_boot: int = 10_000) -> dict:
    """``summary.json`` from the runs: ``runs[seed][variant] = {"metrics": evaluate metrics.json, "rows": ...}``.

    ``metrics`` is the run's ``reports/evaluate/metrics.json`` (the stage's aggregates: what ``per_seed`` lists),
    ``rows`` the run's :func:`collect_run` output (per-sample values: what the paired differences resample).
    The policies are ``sft`` and ``grpo/p3`` (and the baselines) from each seed's ``p3`` run, ``grpo/<v>`` from the
    ``<v>`` run. Every seed is kept; ``sft`` / ``grpo/p3`` missing from a seed is an error, never a silent drop; an
    ablation run for some seeds only is summarized over those and listed under ``"partial"`` (policy -> its seeds;
    its paired differences pair those seeds only).
    """
    seeds = sorted(runs)
    where: dict[str, str] = {"sft": "p3", "grpo/p3": "p3", **{b: "p3" for b in BASELINES}}
    for variant in sorted({v for s in seeds for v in runs[s]} - {"p3"}):
        where[f"grpo/{variant}"] = variant
    policies: dict[str, dict] = {}
    partial: dict[str, list[int]] = {}  # an ablation run for some seeds only: summarized over those, and said so
    ran: dict[str, list[int]] = {}
    for policy, variant in where.items():
        ran[policy] = [s for s in seeds if variant in runs[s] and policy in runs[s][variant]["metrics"]]
        if ran[policy] != seeds:
            if policy in BASELINES:
                continue
            if variant == "p3" or not ran[policy]:
                raise ValueError(f"{policy}: not evaluated in every seed's {variant} run (seeds {seeds})")
            partial[policy] = ran[policy]
        policies[policy] = {}
        for bench, names in BENCH_METRICS.items():
            if bench not in runs[ran[policy][0]][variant]["metrics"][policy]:
                continue
            per = [runs[s][variant]["metrics"][policy][bench] for s in ran[policy]]
            policies[policy][bench] = {
                m: over_seeds([math.nan if p.get(m) is None else p[m] for p in per]) for m in names if m in per[0]
            }
    paired: dict[str, dict] = {}
    for label, a, b in (("p3-sft", "grpo/p3", "sft"), ("p3-planning_only", "grpo/p3", "grpo/planning_only")):
        if a not in policies or b not in policies:
            continue
        paired[label] = {}
        for bench, names in BENCH_METRICS.items():
            pairs = []  # per seed: both policies' rows on the same samples, in one order
            for s in (x for x in seeds if x in ran[a] and x in ran[b]):
                ra = _rows(runs[s][where[a]]["rows"], a, bench)
                rb = _rows(runs[s][where[b]]["rows"], b, bench)
                if set(ra) != set(rb):
                    raise ValueError(f"{label}: seed {s} {bench}: the two policies answered different samples")
                ids = sorted(ra)
                pairs.append(([ra[i] for i in ids], [rb[i] for i in ids]))
            res = {}
            for m in names:
                if not all(pa and m in pa[0] for pa, _ in pairs):
                    continue
                xa = [[r[m] for r in pa] for pa, _ in pairs]
                xb = [[r[m] for r in pb] for _, pb in pairs]
                if not np.isnan(np.concatenate([np.asarray(x) for x in xa + xb])).any():
                    res[m] = paired_bootstrap(xa, xb, n_boot=n_boot)
            if res:
                paired[label][bench] = res
    out = {"seeds": seeds, "policies": policies, "paired": paired}
    if partial:
        out["partial"] = partial
    return out


def _rows(rows: list[dict], model: str, bench: str) -> dict[str, dict]:
    return {r["sample_id"]: r for r in rows if r["model"] == model and r["benchmark"] == bench}


def _get(summary: dict, policy: str, bench: str, metric: str) -> dict | None:
    return summary["policies"].get(policy, {}).get(bench, {}).get(metric)


def goals(summary: dict, curves: dict[str, dict[int, list[dict]]] | None = None) -> list[dict]:
    """The issue's goals (P3-09 item 3) checked against the summary: ``{"goal", "met", "evidence"}`` each.

    A goal whose inputs are missing (an ablation that did not run) is reported as ``met: None`` with the reason.
    ``curves[variant][seed]``: the GRPO curve rows (``step``, ``kl``, ``reward``, ``heldout/reward``...).
    """
    out = []

    def add(goal: str, met, evidence: str) -> None:
        out.append({"goal": goal, "met": met, "evidence": evidence})

    def fmt(x: dict | None) -> str:
        return "n/a" if x is None else f"{x['mean']:.3f} [{x['ci95'][0]:.3f}, {x['ci95'][1]:.3f}]"

    for bench in ("nuscenes", "navsim"):
        u = _get(summary, "sft", bench, "unparsable_rate")
        add(f"SFT unparsable <= 2 % ({bench})", None if u is None else u["mean"] <= 0.02, f"unparsable {fmt(u)}")
    sft_l2, mlp_l2 = (
        _get(summary, "sft", "nuscenes", "stp3/l2_avg"),
        _get(summary, "ego_mlp", "nuscenes", "stp3/l2_avg"),
    )
    add(
        "SFT ST-P3 L2 avg below the ego-status MLP's",
        None if sft_l2 is None or mlp_l2 is None else sft_l2["mean"] < mlp_l2["mean"],
        f"sft {fmt(sft_l2)} m, ego_mlp {fmt(mlp_l2)} m",
    )
    perc = _get(summary, "sft", "nuscenes", "perception")
    add("SFT perception >= 0.2 (nuScenes)", None if perc is None else perc["mean"] >= 0.2, f"perception {fmt(perc)}")
    pair = summary["paired"].get("p3-sft", {})
    l2 = pair.get("nuscenes", {}).get("stp3/l2_avg")
    add("P3-GRPO L2 lower than SFT (CI excludes 0)", None if l2 is None else l2["ci95"][1] < 0, f"p3-sft {fmt(l2)} m")
    pd = pair.get("navsim", {}).get("pdms_v1")
    add("P3-GRPO PDMS higher than SFT (CI excludes 0)", None if pd is None else pd["ci95"][0] > 0, f"p3-sft {fmt(pd)}")
    col = pair.get("nuscenes", {}).get("stp3/collision_avg")
    add("P3-GRPO collision not higher than SFT", None if col is None else col["mean"] <= 0, f"p3-sft {fmt(col)} %")
    po = summary["paired"].get("p3-planning_only", {})
    for m in ("perception", "prediction"):
        vals = [po.get(b, {}).get(m) for b in ("nuscenes", "navsim")]
        vals = [v for v in vals if v is not None]
        add(
            f"P3-GRPO {m} higher than planning-only GRPO",
            None if not vals else all(v["mean"] > 0 for v in vals),
            "; ".join(f"p3-planning_only {fmt(v)}" for v in vals) or "planning_only did not run",
        )
    if curves is not None:
        # before training, every eval_steps, after training: the held-out (validation) reward of each seed's run
        held = [c for c in curves.get("p3", {}).values() if c]
        rises = [_rises([r.get("heldout/reward") for r in c]) for c in held]
        rises = [r for r in rises if r is not None]
        add(
            "P3-GRPO held-out reward rises over training",
            None if not rises else all(r > 0 for r in rises),
            "last - first held-out reward per seed: " + ", ".join(f"{r:+.3f}" for r in rises),
        )
        kl_p3, kl_no = _peak_kl(curves.get("p3", {})), _peak_kl(curves.get("no_kl", {}))
        p3, no = [v for v in kl_p3.values() if v is not None], [v for v in kl_no.values() if v is not None]
        unmeasured = sorted(s for s, v in kl_no.items() if v is None)
        add(
            "no_kl: KL grows far beyond P3-GRPO's (>= 10x its peak)",
            None if not p3 or not no else min(no) >= 10 * max(p3),
            f"peak KL p3 {[round(x, 4) for x in p3]}, no_kl {[round(x, 4) for x in no]}"
            + (f"; no_kl seeds {unmeasured}: no KL logged (run before grpo.measure_kl)" if unmeasured else ""),
        )
    cv = _get(summary, "constant_velocity", "nuscenes", "stp3/l2_avg")
    for policy in ("sft", "grpo/p3"):
        x = _get(summary, policy, "nuscenes", "stp3/l2_avg")
        add(
            f"stretch: {policy} L2 below constant velocity",
            None if x is None or cv is None else x["mean"] < cv["mean"],
            f"{policy} {fmt(x)} m, constant_velocity {fmt(cv)} m",
        )
    return out


def _rises(values: list) -> float | None:
    v = [float(x) for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return None if len(v) < 2 else v[-1] - v[0]
