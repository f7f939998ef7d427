"""report: the paper's tables and figures from this run's outputs, with the paper's published figures beside.

Tables 1-5 (nuScenes L2 / collision in ST-P3 and UniAD conventions; NAVSIM v1 PDMS with NC, DAC, EP, TTC,
Comf; NAVSIM v2 EPDMS with every sub-metric, human filter off / on; the perception / prediction ablation; group
size, history, sensor), the dual-thinking runtime table, and one figure per GRPO curve (KL and each reward
component, every variant that ran). Each table row is labelled paper or ours; an ablation that did not run is
"not run", never zeros (:mod:`autodrive_p3.evaluation.paper_report`). The registry's decision and, when present,
the multi-seed study (reports/reproduction/summary.md) are linked.

Reads:  reports/evaluate/all_metrics.json, reports/grpo/<variant>/{metrics.json,curve.csv}, reports/sft/curve.csv,
        reports/register/decision.json, reports/reproduction/summary.json (optional), reports/evaluate/timings.json
Writes: reports/paper/README.md, reports/paper/figures/*.png (DVC image plots: every GRPO curve column, the SFT
        loss; rendered by `dvc plots show` with no network), reports/paper/metrics.json;
        reports/paper/runtime.md (wall clock: not tracked by DVC)
Run:    python -m stages.report
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from autodrive_p3.atomic import write_text
from autodrive_p3.config import Params, load_params
from autodrive_p3.evaluation.paper_report import NOT_RUN, curve_figures, load_run, sft_figure, tables
from autodrive_p3.tracking import start_run, write_metrics


def registry_summary(decision: dict | None) -> str:
    if decision is None:
        return "The register stage has not run."
    lines = ["| registered model | model | version | outcome |", "|---|---|---|---|"]
    for name, entry in sorted(decision["registered_models"].items()):
        for c in entry["candidates"]:
            lines.append(f"| {name} | {c['model']} | {c['version']} | {c['outcome']} |")
    return (
        "\n".join(lines)
        + "\n\nEvidence (every check, its paired-bootstrap interval): `reports/register/decision.json`."
    )


def main(params: Params) -> dict[str, float]:
    reports = Path(params.common.reports_dir)
    out = reports / "paper"
    figures = out / "figures"
    staging = out / f".figures.tmp-{os.getpid()}"  # only this run's figures, swapped in whole once all are drawn
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    run = load_run(reports)
    timings_file = reports / "evaluate" / "timings.json"
    body = tables(run, params.evaluate.modes[0], params.grpo.variant)
    main_part, runtime = body.rsplit("## Dual thinking modes", 1)
    try:
        drawn = curve_figures(run, staging) + sft_figure(run, staging)
        shutil.rmtree(figures, ignore_errors=True)
        os.replace(staging, figures)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    written = [figures / p.name for p in drawn]
    fig_md = "\n".join(f"![{p.stem}](figures/{p.name})" for p in written) or "No GRPO curve was written."
    repro = "`reports/reproduction/summary.md`" if "reproduction" in run else NOT_RUN + " (python -m flows.reproduce)"
    text = "\n\n".join(
        [
            "# The paper's tables, generated from this run (python -m stages.report; do not edit)",
            main_part.rstrip(),
            "## Dual thinking modes and runtime\n\nWall clock of this machine: [runtime.md](runtime.md) (generated "
            "beside this page, not tracked by DVC).",
            '## GRPO curves: KL and each reward component\n\nPaper: the figure "Training and testing rewards for '
            'perception, prediction, planning, and all reward" (an image; no numbers are printed). Ours:\n\n' + fig_md,
            "## Model registry\n\n" + registry_summary(run.get("register")),
            "## Multi-seed study\n\n" + repro,
        ]
    )
    write_text(out / "README.md", text + "\n")
    if timings_file.is_file():
        run["timings"] = json.loads(timings_file.read_text())
        runtime = tables(run, params.evaluate.modes[0], params.grpo.variant).rsplit("## Dual thinking modes", 1)[1]
    write_text(out / "runtime.md", "## Dual thinking modes" + runtime)
    metrics = {
        "figures": float(len(written)),
        "not_run_cells": float(text.count(NOT_RUN)),
        "grpo_variants_run": float(len(run["grpo"])),
    }
    with start_run(params.tracking, "report", {"evaluate": {"modes": list(params.evaluate.modes)}}) as tracker:
        tracker.log_artifact(out)
        tracker.log_metrics(metrics)
    write_metrics(out / "metrics.json", metrics)
    return metrics


if __name__ == "__main__":
    main(load_params())
