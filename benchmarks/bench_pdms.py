"""Benchmark of the NAVSIM PDM scorer (metrics.pdms): median ms per trajectory on one core, trajectories/s on all.

Scenes are navtest-sized synthetic cases (a road with side streets and car parks: ~70 map polygons, 40 objects on
the 5 s grid), each with 8 random rollouts, the GRPO reward's shape (256 prompts x 8). Reported:

* ``score()`` one trajectory at a time with the case cached, as the issue counts it: the median over trajectories
  of each one's best of 3 runs (reference devkit on these 2-core machines: 87 ms v1, 117 ms v2, 171 ms v2 + filter);
* ``score_many`` of the 8 rollouts in one call, per trajectory;
* the cold first call on a case (case geometry, PDM reference and human simulation built);
* trajectories/s of a process pool over all cores, cold cases included.

    OMP_NUM_THREADS=1 python benchmarks/bench_pdms.py [--cases 24] [--workers N]   (or: make bench)
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from autodrive_p3.metrics import pdms

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the test scenes, also under `make bench`
from tests.unit.metrics.pdms_scenes import base_case, obj, rect  # noqa: E402

MODES = (("v1", False), ("v2", False), ("v2", True))


def navtest_like_case(seed: int) -> tuple[dict, np.ndarray]:
    """A busy case and 8 rollouts (8, 8, 3) around the reference."""
    rng = np.random.default_rng(seed)
    v = float(rng.uniform(3.0, 14.0))
    case = base_case(v, token=f"bench{seed}")
    extra = []
    for i, x0 in enumerate(range(-40, 200, 12)):  # side streets and parking along the road
        extra.append({"id": f"S{i}", "layer": "ROADBLOCK", "polygon": rect(x0, x0 + 8, 7.0, 30.0)})
        extra.append({"id": f"SL{i}", "layer": "LANE", "polygon": rect(x0, x0 + 4, 7.0, 30.0)})
        extra.append({"id": f"P{i}", "layer": "CARPARK_AREA", "polygon": rect(x0, x0 + 10, -12.0, -3.5)})
    case["map"] += extra
    kinds = ["VEHICLE"] * 6 + ["PEDESTRIAN", "BICYCLE", "TRAFFIC_CONE", "BARRIER"]
    case["objects"] = [
        obj(
            f"o{i}",
            float(rng.uniform(-30, 90)),
            float(rng.choice([-1.75, 1.75, 5.25, rng.uniform(-10, 20)])),
            float(rng.uniform(0, 13)),
            kind=str(rng.choice(kinds)),
        )
        for i in range(40)
    ]
    t = 0.5 * np.arange(1, 9)
    rollouts = []
    for _ in range(8):
        acc, lat = rng.uniform(-2.5, 1.5), rng.uniform(-2.0, 2.0)
        x = np.maximum.accumulate(np.maximum(v * t + 0.5 * acc * t**2, 0.0))
        y = lat * (t / 4.0) ** 2
        heading = np.arctan2(np.gradient(y), np.maximum(np.gradient(x), 1e-3)) * (x[-1] > 1.0)
        rollouts.append(np.stack([x, y, heading], axis=1))
    return case, np.array(rollouts)


def _best_ms(fn, repeats: int) -> tuple[float, float]:
    """Best of ``repeats`` (wall ms, CPU ms of this process): the minimum is the least disturbed by other processes,
    and CPU time does not count the time other processes hold the core (the machines are shared)."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return 1e3 * min(wall), 1e3 * min(cpu)


def _pool_task(args: tuple[int, str, bool]) -> int:
    seed, version, hpf = args
    case, rollouts = navtest_like_case(seed)
    for r in rollouts:
        pdms.score(case, r, version, hpf)
    return len(rollouts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=24)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    data = [navtest_like_case(s) for s in range(args.cases)]
    print(f"{args.cases} cases x 8 rollouts; objects/case 40; map polygons/case {len(data[0][0]['map'])}")
    for version, hpf in MODES:
        label = f"{version}{' +human filter' if hpf else ''}"
        cold = []
        for case, rollouts in data:  # first call on each case: geometry + reference (+ human) built
            pdms._CACHE.pop(id(case), None)
            t0 = time.process_time()
            pdms.score(case, rollouts[0], version, hpf)
            cold.append(time.process_time() - t0)
        per_traj = []
        for case, rollouts in data:
            for r in rollouts:
                per_traj.append(_best_ms(lambda c=case, r=r, v=version, h=hpf: pdms.score(c, r, v, h), 3))
        batched = [_best_ms(lambda c=c, r=r, v=version, h=hpf: pdms.score_many(c, r, v, h), 3) for c, r in data]
        wall, cpu = np.array(per_traj).T
        b_wall, b_cpu = np.array(batched).T / 8
        print(
            f"{label:16s} one core: score() median {np.median(cpu):5.2f} ms CPU / {np.median(wall):5.2f} ms wall "
            f"per traj (p90 CPU {np.percentile(cpu, 90):5.2f}); score_many(8) {np.median(b_cpu):5.2f} ms CPU / "
            f"{np.median(b_wall):5.2f} wall per traj; cold first call {1e3 * statistics.median(cold):5.2f} ms CPU"
        )
        tasks = [(s, version, hpf) for s in range(args.cases)]
        with mp.get_context("spawn").Pool(args.workers) as pool:
            pool.map(_pool_task, tasks[: args.workers])  # warm the workers up (imports)
            t0 = time.perf_counter()
            n = sum(pool.map(_pool_task, tasks, chunksize=1))
            dt = time.perf_counter() - t0
        print(f"{label:16s} {args.workers} workers: {n / dt:7.1f} trajectories/s (cold cases included)")


if __name__ == "__main__":
    main()
