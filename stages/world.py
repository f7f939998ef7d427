"""Stage `world`: build the synthetic driving world in the real nuScenes and NAVSIM on-disk formats.

Reads:  params.yaml `common` (seed, data_dir) and `world` (sizes, resolution, traffic, command mix, scale).
Writes: ${common.data_dir}/world/nuscenes (a dataroot the official nuscenes-devkit loads: `<world.version>/*.json`,
        samples/, maps/, can_bus/), ${common.data_dir}/world/navsim (navsim_logs/<split>/*.pkl,
        sensor_blobs/<split>/..., metric_cases/<split>.jsonl), reports/world/metrics.json (+ MLflow).
Run:    dvc repro world   (or: python -m stages.world)

Same seed, same bytes: every scene is a pure function of (seed, source, index); outputs replace the old ones
atomically. `world.scale: paper` switches to the paper's sizes (850 scenes / 1382 logs) for benchmarks.
"""

from __future__ import annotations

from pathlib import Path

from autodrive_p3.config import Params, load_params, to_dict
from autodrive_p3.tracking import start_run, write_metrics
from autodrive_p3.world.build import build_world


def main(params: Params) -> dict[str, float]:
    out = Path(params.common.data_dir) / "world"
    with start_run(params.tracking, "world", {"common": to_dict(params.common), "world": to_dict(params.world)}) as t:
        metrics = build_world(params.world, params.common.seed, out)
        t.log_metrics(metrics)
        report = Path(params.common.reports_dir) / "world" / "metrics.json"
        report.parent.mkdir(parents=True, exist_ok=True)
        write_metrics(report, metrics)
        t.log_artifact(report)
    return metrics


if __name__ == "__main__":
    main(load_params())
