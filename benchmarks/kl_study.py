"""KL to the reference and reward over a longer GRPO run: P3-GRPO (beta 0.01) against no_kl (beta 0), from curves.

The paper's KL-vs-step figure (Fig. "KL ablation"): without the KL term the policy drifts from the SFT reference
and the reward degrades or oscillates. The reproduction's 12 demo steps are too short to show it (docs/demo.md),
so this reads the ``curve.csv`` of two longer GRPO runs (the stage's own curve: ``kl`` is logged for no_kl too,
through ``grpo.measure_kl``) and prints, per window of ``--window`` steps, the mean KL and the mean training
reward of each, then draws ``kl.png`` and ``reward.png`` with the reproduction report's own plotter.

Run (the runs of docs/demo.md "A longer KL study"):
    python benchmarks/kl_study.py p3=reports/levers/kl/p3/curve.csv no_kl=reports/levers/kl/no_kl/curve.csv \\
        --window 10 --out reports/levers/kl
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from autodrive_p3.evaluation.report_reproduction import plot_curves, read_curve


def windows(rows: list[dict[str, float]], key: str, width: int) -> list[tuple[int, int, float]]:
    """(first step, last step, mean of ``key``) per consecutive window of ``width`` steps.

    >>> windows([{"step": s, "kl": s / 10} for s in range(1, 5)], "kl", 2)
    [(1, 2, 0.15), (3, 4, 0.35)]
    """
    pts = [(int(r["step"]), r[key]) for r in rows if key in r]
    out = []
    for i in range(0, len(pts), width):
        chunk = pts[i : i + width]
        out.append((chunk[0][0], chunk[-1][0], round(float(np.mean([v for _, v in chunk])), 6)))
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("curves", nargs="+", help="variant=path/to/curve.csv")
    ap.add_argument("--window", type=int, default=10)
    ap.add_argument("--out", default="", help="folder for kl.png and reward.png (none: no plots)")
    a = ap.parse_args(argv)
    curves = {}
    for item in a.curves:
        variant, _, path = item.partition("=")
        if not path:
            raise SystemExit(f"{item!r}: expected variant=path/to/curve.csv")
        curves[variant] = read_curve(Path(path))
    for key in ("kl", "reward/total"):
        print(f"{key} (mean per window of {a.window} steps)")
        print("| steps | " + " | ".join(curves) + " |")
        print("| --- |" + " --- |" * len(curves))
        table = {v: windows(rows, key, a.window) for v, rows in curves.items()}
        for i, (first, last, _) in enumerate(next(iter(table.values()))):
            cells = [f"{t[i][2]:.4f}" if i < len(t) else "-" for t in table.values()]
            print(f"| {first}-{last} | " + " | ".join(cells) + " |")
        peaks = {v: max(r.get(key, float("-inf")) for r in rows) for v, rows in curves.items()}
        print("peak: " + ", ".join(f"{v} {p:.4f}" for v, p in peaks.items()) + "\n")
    if a.out:
        Path(a.out).mkdir(parents=True, exist_ok=True)
        for path in plot_curves({v: {0: rows} for v, rows in curves.items()}, Path(a.out)):
            print("wrote", path)


if __name__ == "__main__":
    main()
