"""Tuning runs of the embedded default: stages called in process with params overridden; prints wall / CPU time.

Run from a throwaway clone (it writes data/, models/, reports/ there), e.g.
    python benchmarks/bench_tune.py world build_data base_model sft evaluate grpo \\
        world.nuscenes.scenes=16 world.navsim.scenes=8 sft.trainer.num_train_epochs=8 sft.register=false
Overrides are ``section.key=value`` (YAML values; write floats with a dot: 6.0e-3). Without stage names it runs
base_model, sft, evaluate. ``evaluate.models`` defaults to ``[sft]`` here (override it to score the baselines).
Used for the "Tuning" table of docs/policy-sft-evaluate.md.
"""

from __future__ import annotations

import importlib
import json
import resource
import sys
import time
from pathlib import Path

from autodrive_p3.config import Params, from_dict, load_params, read_yaml, to_dict


def override(params: Params, items: list[str]) -> Params:
    d = to_dict(params)
    for item in items:
        key, value = item.split("=", 1)
        *path, last = key.split(".")
        node = d
        for p in path:
            node = node[p]
        node[last] = read_yaml(value)  # as `dvc exp run -S` parses a value (YAML 1.2)
    return from_dict(Params, d, "override")


def main(argv: list[str]) -> None:
    items = ["evaluate.models=[sft]"] + [a for a in argv if "=" in a]
    stages = [a for a in argv if "=" not in a] or ["base_model", "sft", "evaluate"]
    params = override(load_params(), items)
    for name in stages:
        r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.time()
        metrics = importlib.import_module(f"stages.{name}").main(params)
        r1 = resource.getrusage(resource.RUSAGE_SELF)
        cpu = r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime
        print(f"STAGE {name} wall {time.time() - t0:.1f}s cpu {cpu:.1f}s", flush=True)
        if name in ("sft", "grpo"):
            print(name.upper(), json.dumps({k: round(v, 4) for k, v in metrics.items()}))
        if name == "evaluate":
            report = json.loads((Path(params.common.reports_dir) / "evaluate" / "metrics.json").read_text())
            for model in params.evaluate.models:
                for bench in params.evaluate.benchmarks:
                    m = report[model][bench]
                    print("EVAL", model, bench, {k: m.get(k) for k in ("n", "unparsable_rate", "stp3/l2_avg")})


if __name__ == "__main__":
    main(sys.argv[1:])
