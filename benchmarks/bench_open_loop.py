"""Benchmark: nuScenes open-loop metric (L2 + box collision) over the 6019 val samples, both conventions.

Run: ``PYTHONPATH=src python benchmarks/bench_open_loop.py [--n 6019] [--repeat 3]``. Target: < 2 s per call of
``evaluate`` (vectorised). Also times the rasteriser (stored boxes -> occupancy) on a subset, for information.
Synthetic inputs: random smooth trajectories, occupancy with ~2 % of cells set (1.4 GB of bool at N = 6019).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from autodrive_p3.metrics.occupancy import rasterize
from autodrive_p3.metrics.open_loop import GRID, evaluate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=6019)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--raster-n", type=int, default=500)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    gt = np.cumsum(rng.normal([0, 2], [0.3, 1.0], (args.n, 6, 2)), axis=1)
    pred = gt + rng.normal(0, 1.0, gt.shape)
    mask = np.ones((args.n, 6), bool)
    occ = np.zeros((args.n, 6, GRID, GRID), bool)
    occ.reshape(-1)[rng.integers(0, occ.size, occ.size // 50)] = True
    print(f"open-loop metric, N = {args.n}, occupancy {occ.nbytes / 1e9:.2f} GB")
    for convention in ("stp3", "uniad"):
        times, cpu = [], []
        for _ in range(args.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            out = evaluate(pred, gt, occ, mask=mask, convention=convention)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        print(
            f"  evaluate({convention}): wall best {min(times):.3f} s, median {np.median(times):.3f} s; CPU best "
            f"{min(cpu):.3f} s (l2_3s {out['l2_3s']:.3f} m, collision_3s {out['collision_3s']:.4f}; target < 2 s)"
        )
    # Rasteriser: ~30 future boxes per frame (nuScenes val has ~30 annotations per key frame within 50 m).
    records = []
    for i in range(args.raster_n):
        boxes = [
            {
                "step": int(t),
                "x": float(rng.uniform(-50, 50)),
                "y": float(rng.uniform(-50, 50)),
                "yaw": float(rng.uniform(-math.pi, math.pi)),
                "length": float(rng.uniform(0.5, 10)),
                "width": float(rng.uniform(0.5, 3)),
                "category": str(rng.choice(["vehicle.car", "human.pedestrian.adult", "vehicle.truck"])),
                "seen": bool(rng.random() < 0.8),
            }
            for t in range(1, 7)
            for _ in range(30)
        ]
        records.append({"metric_ref": str(i), "valid": [True] * 6, "boxes": boxes})
    for convention in ("stp3", "uniad"):
        t0 = time.perf_counter()
        rasterize(records, convention)
        dt = time.perf_counter() - t0
        print(
            f"  rasterize({convention}): {dt:.3f} s for {args.raster_n} samples x 6 frames x 30 boxes "
            f"-> {dt / args.raster_n * 6019:.1f} s extrapolated to 6019 samples"
        )


if __name__ == "__main__":
    main()
