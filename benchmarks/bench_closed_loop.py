"""Benchmark of the closed loop: simulated seconds per wall second on one core, rendering included, policy apart.

The world (every agent's IDM / yielding at 10 Hz, the lights), the expert rollout behind each prompt's command,
NAVSIM's LQR tracker + kinematic bicycle on each plan, the three cameras rendered and stitched through the
datasets' JPEG round trips every 0.5 s, and the episode metrics, for ``--episodes`` episodes of params.yaml's
``closed_loop`` section. The policy is constant velocity (microseconds), and its ``generate`` time is reported
apart; the figure without rendering (what a policy that reads no images costs) is printed beside it.

The process is pinned to one core (``os.sched_setaffinity``) with one BLAS / torch thread. Goal: >= 10 simulated
seconds per wall second, rendering included (issue P3-15). On a shared machine the wall figure drops with the
load; ``sim_s_per_cpu_s`` (this process's CPU time) is what an idle core would give.

``--repeat N`` runs each figure N times and keeps the fastest run (by CPU time): on a loaded machine one run's
CPU time varies by +-30 %.

Run: ``python benchmarks/bench_closed_loop.py [--episodes 4 --duration 10 --repeat 3]`` (prints JSON; nothing
asserted).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from autodrive_p3.config import load_params  # noqa: E402
from autodrive_p3.evaluation.baselines import BaselinePolicy  # noqa: E402
from autodrive_p3.evaluation.closed_loop import drive, expert_progress  # noqa: E402
from autodrive_p3.evaluation.closed_loop_metrics import episode_metrics  # noqa: E402
from autodrive_p3.world.sim import DT  # noqa: E402


def run(params, render: bool, goals: list[float]) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        t0, c0 = time.perf_counter(), time.process_time()
        n = params.closed_loop.episodes
        d = drive(BaselinePolicy("constant_velocity"), "cv", params, "fast", frames_dir=Path(tmp),
                  render_episodes=n if render else 0, goals=goals)  # fmt: skip
        t1 = time.perf_counter()
        for ep in d.episodes:
            episode_metrics(ep, params.closed_loop.penalties)
        t2, c2 = time.perf_counter(), time.process_time()
    simulated = sum(ep.n_steps * DT for ep in d.episodes)
    sim_wall = d.sim_s + (t2 - t1)  # world + tracker (+ rendering) + metrics, the policy's generate apart
    return {
        "simulated_s": simulated,
        "wall_s": t2 - t0,
        "policy_s": d.policy_s,
        "metrics_s": t2 - t1,
        "sim_s_per_wall_s": simulated / sim_wall,
        # CPU seconds of this process (policy included, a few ms): the figure on an idle core when others load it
        "sim_s_per_cpu_s": simulated / (c2 - c0),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--duration", type=float, default=10.0, help="control seconds per episode")
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--repeat", type=int, default=1, help="runs per figure; the fastest (CPU time) is kept")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    import torch

    torch.set_num_threads(1)
    p = load_params(args.params)
    p = dataclasses.replace(p, closed_loop=dataclasses.replace(p.closed_loop, episodes=args.episodes,
                                                                duration_s=args.duration))  # fmt: skip
    goals = [expert_progress(p, i) for i in range(args.episodes)]
    out = {}
    for key, render in (("rendered", True), ("not_rendered", False)):
        out[key] = max((run(p, render, goals) for _ in range(args.repeat)), key=lambda r: r["sim_s_per_cpu_s"])
    out["cores"], out["repeat"] = 1, args.repeat
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
