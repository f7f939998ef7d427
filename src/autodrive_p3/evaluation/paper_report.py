"""The paper's tables and figures, generated from one run's outputs, with the paper's published figures beside.

Ours: the evaluate stage's ``all_metrics.json`` (every sub-metric), each GRPO variant's ``metrics.json`` and
``curve.csv``, the register stage's ``decision.json`` and, when present, the multi-seed study's
``reports/reproduction/summary.json``. Paper: the numbers printed in ``paper/autodrive-p3.tex`` (:data:`PAPER`,
each with its table label), on real nuScenes / NAVSIM with Qwen2.5-VL-3B. Ours run on the embedded synthetic
world with the tiny model unless a profile says otherwise: the columns are labelled, never mixed.

An ablation or mode that did not run is written ``not run``; a metric the run did not produce is ``n/a``; a paper
cell printed as ``-`` stays ``-``. Nothing is filled with zeros.

Units follow the paper: L2 in m, collision in %, NAVSIM scores in % (ours are stored as fractions and shown x 100).

Example:
    >>> cell(None), cell(0.123456), cell(0.5, 100)
    ('n/a', '0.123', '50.0')
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

NOT_RUN = "not run"
OURS = "ours (embedded world, tiny model)"
PAPER_LABEL = "paper (real data, Qwen2.5-VL-3B)"

# Published figures, copied from paper/autodrive-p3.tex (label of each table); None = printed as "-" / "--".
PAPER = {
    "nuscenes": {  # table:nuscenes: L2 (m) 1s 2s 3s avg, collision (%) 1s 2s 3s avg
        "fast": [0.16, 0.31, 0.56, 0.34, 0.00, 0.04, 0.20, 0.08],
        "detailed": [0.15, 0.30, 0.54, 0.33, 0.00, 0.02, 0.15, 0.06],
    },
    "navsim_v1": {  # table:navsim: NC DAC EP TTC Comf PDMS
        "fast": [98.9, 97.7, 83.7, 96.6, 99.9, 90.2],
        "detailed": [99.1, 97.4, 84.8, 96.5, 100.0, 90.6],
    },
    "navsim_v2": {  # table:navsimv2: NC DAC DDC TLC EP TTC LK HC EC EPDMS (filter off), EPDMS (filter on)
        "fast": [98.9, 97.6, 98.9, 99.8, 86.8, 98.5, 95.4, 98.3, 80.6, 85.2, 88.7],
        "detailed": [99.1, 97.4, 99.2, 99.8, 88.0, 98.7, 96.3, 98.3, 85.5, 86.2, 89.9],
    },
    "ablation": {  # table:nuScenes_ablation: perception, prediction, collision (%) 1s 2s 3s avg
        "sft": [0.33, 0.23, 0.01, 0.08, 0.40, 0.17],
        "planning_only": [None, None, 0.03, 0.08, 0.24, 0.12],
        "p3": [0.64, 0.54, 0.00, 0.02, 0.15, 0.06],
    },
    "setting": {  # table:Ablation_setting: L2 (m) 1s 2s 3s avg, collision (%) 1s 2s 3s avg
        "group4": [0.17, 0.32, 0.65, 0.38, 0.01, 0.06, 0.30, 0.13],
        "no_history": [0.17, 0.33, 0.68, 0.39, 0.02, 0.07, 0.33, 0.14],
        "image_only": [0.16, 0.32, 0.61, 0.36, 0.01, 0.05, 0.26, 0.12],
        "p3": [0.15, 0.30, 0.54, 0.33, 0.00, 0.02, 0.15, 0.06],
    },
    "runtime": {"fast": [0.34, 0.08, 1.0], "detailed": [0.33, 0.06, 0.5]},  # tab:runtime: L2, collision, FPS
}
SETTINGS = {"group4": ("4", "yes", "video"), "no_history": ("8", "no", "video"), "image_only": ("8", "yes", "image")}
SETTINGS["p3"] = ("8", "yes", "video")


def cell(x, scale: float = 1.0, digits: int | None = None) -> str:
    """A table cell: ``n/a`` for a missing or NaN value, else the number (3 decimals, 1 for percentages)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    d = digits if digits is not None else (1 if scale == 100 else 3)
    return f"{x * scale:.{d}f}"


def paper_cell(x, digits: int = 2) -> str:
    """A published figure as printed (2 decimals for nuScenes, 1 for NAVSIM percentages); ``-`` where none is."""
    return "-" if x is None else f"{x:.{digits}f}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join([*lines, *("| " + " | ".join(r) + " |" for r in rows)])


def load_run(reports: Path) -> dict:
    """What the report reads from ``reports`` (missing files are simply absent from the result)."""
    ev = reports / "evaluate"
    full = ev / "all_metrics.json" if (ev / "all_metrics.json").is_file() else ev / "metrics.json"
    run: dict = {"evaluate": json.loads(full.read_text()) if full.is_file() else {}, "grpo": {}, "curves": {}}
    for d in sorted((reports / "grpo").glob("*/")) if (reports / "grpo").is_dir() else []:
        if (d / "metrics.json").is_file():
            run["grpo"][d.name] = json.loads((d / "metrics.json").read_text())
        if (d / "curve.csv").is_file():
            with (d / "curve.csv").open() as f:
                run["curves"][d.name] = list(csv.DictReader(f))
    if (reports / "sft" / "curve.csv").is_file():
        with (reports / "sft" / "curve.csv").open() as f:
            run["sft_curve"] = list(csv.DictReader(f))
    for key, path in (("register", "register/decision.json"), ("reproduction", "reproduction/summary.json")):
        if (reports / path).is_file():
            run[key] = json.loads((reports / path).read_text())
    return run


def _nuscenes_row(m: dict | None, convention: str) -> list[str]:
    if m is None:
        return [NOT_RUN] * 8
    keys = [f"{convention}/l2_{t}s" for t in (1, 2, 3)] + [f"{convention}/l2_avg"]
    keys += [f"{convention}/collision_{t}s" for t in (1, 2, 3)] + [f"{convention}/collision_avg"]
    return [cell(m.get(k), digits=2) for k in keys]


def tables(run: dict, mode: str, variant: str = "p3") -> str:
    """The markdown of Tables 1-5 and the runtime table (paper rows beside ours, each row labelled)."""
    ev = run["evaluate"]
    grpo = f"grpo/{variant}"

    def bench(model: str, b: str) -> dict | None:
        return ev.get(model, {}).get(b)

    out = [f"Ours: `{mode}` mode, the models and baselines of this run's evaluate stage. Paper: real data, 3B model."]
    head = ["policy", "convention", "L2 1s", "L2 2s", "L2 3s", "L2 avg", "col 1s", "col 2s", "col 3s", "col avg"]
    rows = [
        [f"{PAPER_LABEL} Ours-{m.title()}", "paper", *map(paper_cell, PAPER["nuscenes"][m])] for m in PAPER["nuscenes"]
    ]
    for model in [grpo, "sft", "constant_velocity", "ego_mlp"]:
        for conv in ("stp3", "uniad"):
            rows.append([f"{OURS}: {model}", conv, *_nuscenes_row(bench(model, "nuscenes"), conv)])
    out += ["## Table 1: nuScenes open-loop planning (L2 m, collision %)", _table(head, rows)]

    head = ["policy", "NC", "DAC", "EP", "TTC", "Comf", "PDMS"]
    rows = [[f"{PAPER_LABEL} Ours-{m.title()}", *(paper_cell(x, 1) for x in v)] for m, v in PAPER["navsim_v1"].items()]
    for model in [grpo, "sft", "constant_velocity", "ego_mlp"]:
        m = bench(model, "navsim")
        keys = ["pdms_v1/nc", "pdms_v1/dac", "pdms_v1/ep", "pdms_v1/ttc", "pdms_v1/comfort", "pdms_v1"]
        rows.append([f"{OURS}: {model}", *([NOT_RUN] * 6 if m is None else [cell(m.get(k), 100) for k in keys])])
    out += ["## Table 2: NAVSIM v1 (PDMS and sub-scores, %)", _table(head, rows)]

    subs = ["nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc", "ec"]
    head = ["policy", *(s.upper() for s in subs), "EPDMS filter off", "EPDMS filter on"]
    rows = [[f"{PAPER_LABEL} Ours-{m.title()}", *(paper_cell(x, 1) for x in v)] for m, v in PAPER["navsim_v2"].items()]
    for model in [grpo, "sft", "constant_velocity", "ego_mlp"]:
        m = bench(model, "navsim")
        keys = [f"epdms_v2/{s}" for s in subs] + ["epdms_v2", "epdms_v2_hpf"]
        rows.append([f"{OURS}: {model}", *([NOT_RUN] * 11 if m is None else [cell(m.get(k), 100) for k in keys])])
    out += ["## Table 3: NAVSIM v2 (EPDMS, every sub-metric, human filter off / on, %)", _table(head, rows)]

    head = ["policy", "source", "perception", "prediction", "col 1s", "col 2s", "col 3s", "col avg"]
    rows = []
    for key, model, label in (("sft", "sft", "SFT only"), ("planning_only", "grpo/planning_only",
                              "SFT + planning-only GRPO"), ("p3", "grpo/p3", "SFT + P3-GRPO")):  # fmt: skip
        rows.append([label, PAPER_LABEL, *map(paper_cell, PAPER["ablation"][key])])
        m = bench(model, "nuscenes")
        keys = ["perception", "prediction"] + [f"stp3/collision_{t}s" for t in (1, 2, 3)] + ["stp3/collision_avg"]
        rows.append([label, OURS, *([NOT_RUN] * 6 if m is None else [cell(m.get(k), digits=2) for k in keys])])
    out += [
        "## Table 4: perception / prediction / planning ablation (nuScenes; ours: ST-P3 collision)",
        _table(head, rows),
    ]

    head = ["setting", "group", "history", "sensor", "source", "L2 1s", "L2 2s", "L2 3s", "L2 avg",
            "col 1s", "col 2s", "col 3s", "col avg"]  # fmt: skip
    rows = []
    for key, (group, hist, sensor) in SETTINGS.items():
        rows.append([key, group, hist, sensor, PAPER_LABEL, *map(paper_cell, PAPER["setting"][key])])
        rows.append([key, group, hist, sensor, OURS, *_nuscenes_row(bench(f"grpo/{key}", "nuscenes"), "stp3")])
    out += ["## Table 5: training settings (nuScenes; ours: ST-P3 convention)", _table(head, rows)]

    head = ["mode", "source", "avg L2 (m)", "avg collision (%)", "FPS (Hz)"]
    rows = []
    timings = run.get("timings", {})
    for m in ("detailed", "fast"):
        l2, col, fps = PAPER["runtime"][m]
        rows.append([m, PAPER_LABEL, paper_cell(l2), paper_cell(col), paper_cell(fps, 1)])
        ours = bench(grpo, "nuscenes") if m == mode else None
        hz = timings.get(grpo, {}).get("nuscenes", {}).get("hz") if ours is not None else None
        vals = [NOT_RUN] * 3
        if ours is not None:
            vals = [cell(ours.get("stp3/l2_avg"), digits=2), cell(ours.get("stp3/collision_avg"), digits=2)]
            vals.append(cell(hz, digits=1))
        rows.append([m, f"{OURS} ({grpo})", *vals])
    out += ["## Dual thinking modes and runtime (nuScenes; ours: this machine's wall clock)", _table(head, rows)]
    return "\n\n".join(out) + "\n"


def curve_figures(run: dict, out: Path) -> list[Path]:
    """One PNG per GRPO curve column (KL and each reward component), every variant that ran as one line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = run["curves"]
    columns = sorted({k for rows in curves.values() for k in (rows[0] if rows else {})})
    wanted = [c for c in columns if c == "kl" or c.startswith("reward/")]
    written = []
    for col in wanted:
        fig, ax = plt.subplots(figsize=(5, 3.2))
        for variant, rows in sorted(curves.items()):
            pts = [(float(r["step"]), float(r[col])) for r in rows if r.get(col) not in (None, "")]
            if pts:
                ax.plot(*zip(*pts, strict=True), marker="o", label=f"grpo/{variant}")
        ax.set_xlabel("GRPO step")
        ax.set_ylabel(col)
        ax.set_title(f"{col} ({OURS})", fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = out / f"{col.replace('/', '_')}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


def sft_figure(run: dict, out: Path) -> list[Path]:
    """``sft_loss.png``: the SFT training loss per step (``reports/sft/curve.csv``); none without that curve.

    An image plot, like the GRPO figures: ``dvc plots show`` renders it with no network (a CSV plot needs vega,
    which DVC's HTML loads from a CDN)."""
    pts = [(float(r["step"]), float(r["loss"])) for r in run.get("sft_curve", []) if r.get("loss") not in (None, "")]
    if not pts:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(*zip(*pts, strict=True), marker="o", markersize=2, label="sft")
    ax.set_xlabel("SFT step")
    ax.set_ylabel("loss")
    ax.set_title(f"SFT loss ({OURS})", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / "sft_loss.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return [path]
