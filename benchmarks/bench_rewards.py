"""Benchmark: the four P3-GRPO rewards on one GRPO step at paper scale (256 prompts x 8 = 2048 completions).

Run: ``PYTHONPATH=src python benchmarks/bench_rewards.py [--n 2048] [--repeat 5]``. Target: < 0.5 s for all four
rewards together, parse cache cleared before each repeat (every completion of a step is new text).
Synthetic completions: detailed-mode answers (~600 characters of reasoning) with 1-6 key objects, boxes jittered
around the ground truth, 6 waypoints; 5 % are truncated (unparsable).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from autodrive_p3.answer import TAGS, _parse_text
from autodrive_p3.boxes import _match
from autodrive_p3.rewards import REWARDS

NAMES = ("format", "perception", "prediction", "planning")
ACTIONS = ("stop", "straight", "left", "right")


def make_batch(n: int, rng: np.random.Generator) -> tuple[list[str], dict]:
    completions, key_objects, futures = [], [], []
    for i in range(n):
        if i % 8 == 0:  # one prompt (ground truth) per group of 8
            k = int(rng.integers(1, 7))
            xy = rng.uniform(0, 380, (k, 2))
            boxes = np.concatenate([xy, xy + rng.uniform(10, 60, (k, 2))], 1)
            objs = [
                {"label": "car", "bbox_2d": b.round(1).tolist(), "action": str(rng.choice(ACTIONS)), "distance": 10.0}
                for b in boxes
            ]
            future = np.cumsum(rng.normal([0, 2], [0.3, 1.0], (6, 2)), 0).round(2).tolist()
        jitter = rng.normal(0, 4, (len(objs), 4))
        perc = [
            {"bbox_2d": (np.array(o["bbox_2d"]) + j).round(1).tolist(), "label": o["label"]}
            for o, j in zip(objs, jitter, strict=True)
        ]
        pred = [{"bbox_2d": p["bbox_2d"], "action": str(rng.choice(ACTIONS))} for p in perc]
        plan = (np.array(future) + rng.normal(0, 0.8, (6, 2))).round(2).tolist()
        think = "The scene shows several vehicles ahead; " * 5
        values = (think, json.dumps(perc), think, json.dumps(pred), think, json.dumps(plan))
        text = "\n".join(f"<{t}>{v}</{t}>" for t, v in zip(TAGS, values, strict=True))
        if rng.random() < 0.05:
            text = text[: int(rng.integers(10, len(text) - 1))]
        completions.append(f"{text} ")  # unique text per completion (no cross-repeat cache hits)
        key_objects.append(objs)
        futures.append(future)
    return completions, {"key_objects": key_objects, "future": futures}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2048)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    completions, cols = make_batch(args.n, rng)
    per_reward = {name: [] for name in NAMES}
    totals, cpu = [], []
    for _ in range(args.repeat):
        _parse_text.cache_clear()
        _match.cache_clear()
        t_start, c_start = time.perf_counter(), time.process_time()
        for name in NAMES:
            t0 = time.perf_counter()
            values = REWARDS[name](completions, **cols)
            per_reward[name].append(time.perf_counter() - t0)
            assert len(values) == args.n
        totals.append(time.perf_counter() - t_start)
        cpu.append(time.process_time() - c_start)
    print(f"P3-GRPO rewards, {args.n} completions (parse cache cleared per repeat, {args.repeat} repeats)")
    for name in NAMES:
        print(f"  {name:<10}: median {np.median(per_reward[name]) * 1e3:7.1f} ms (wall)")
    print(
        f"  all four  : wall best {min(totals):.3f} s, median {np.median(totals):.3f} s; CPU best {min(cpu):.3f} s, "
        f"median {np.median(cpu):.3f} s (target < 0.5 s; wall includes waiting for a shared core)"
    )
    fmt = REWARDS["format"](completions, **cols)
    print(f"  parsed: {sum(fmt):.0f} / {args.n}")


if __name__ == "__main__":
    main()
