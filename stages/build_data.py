"""build_data: the synthetic (or real) nuScenes and NAVSIM roots -> P3 samples, frames and collision GT.

For nuScenes, every ``build_data.nuscenes_splits`` entry (P3 split -> devkit split) of the dataroot
``${common.data_dir}/${build_data.nuscenes_root}`` (version ``build_data.nuscenes_version``) is read with the official
nuscenes-devkit; for NAVSIM every ``build_data.navsim_splits`` entry (P3 split -> ``navsim_logs`` folder) of
``${common.data_dir}/${build_data.navsim_root}``. Labels follow ``build_data.{command,keyobjects,action}``
(see ``autodrive_p3.data.keyobjects``). ``build_data.val_fraction`` of the train scenes / logs become split ``val``
(held out for recipe and checkpoint choices; ``data.build.hold_out_val``). The same functions back
``autodrive-p3 build nuscenes|navsim``.

Reads:  ${common.data_dir}/${build_data.nuscenes_root}, ${common.data_dir}/${build_data.navsim_root}
Writes: ${common.data_dir}/p3/nuscenes/{samples.parquet,occupancy.parquet,frames/},
        ${common.data_dir}/p3/navsim/{samples.parquet,frames/}, reports/build_data/metrics.json
Run:    python -m stages.build_data
"""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path

from autodrive_p3.config import Params, load_params, to_dict
from autodrive_p3.data.build import navsim_to_files, nuscenes_to_files, rules_from
from autodrive_p3.progress import counter
from autodrive_p3.tracking import start_run, write_metrics


def main(params: Params) -> dict[str, float]:
    cfg, data = params.build_data, Path(params.common.data_dir)
    rules = rules_from(cfg)
    metrics: dict[str, float] = {}
    for source in ("nuscenes", "navsim"):
        t0 = time.perf_counter()
        out = data / "p3" / source
        bar, update = counter(f"build_data {source}", "key frame" if source == "nuscenes" else "log")
        if source == "nuscenes":
            build = nuscenes_to_files(
                data / cfg.nuscenes_root,
                cfg.nuscenes_version,
                cfg.nuscenes_splits,
                out / "samples.parquet",
                out / "occupancy.parquet",
                out / "frames",
                rules,
                progress=update,
                workers=cfg.workers,
                val_fraction=cfg.val_fraction,
                seed=params.common.seed,
            )
        else:
            build = navsim_to_files(
                data / cfg.navsim_root,
                cfg.navsim_splits,
                out / "samples.parquet",
                out / "frames",
                rules,
                cfg.navsim_frame_interval,
                cfg.large_vehicle_length_m,
                progress=update,
                val_fraction=cfg.val_fraction,
                seed=params.common.seed,
            )
        bar.close()
        seconds = time.perf_counter() - t0
        n = len(build.samples)
        metrics[f"{source}_samples"] = float(n)
        for split, count in sorted(Counter(s.split for s in build.samples).items()):
            metrics[f"{source}_samples_{split}"] = float(count)
        n_key = sum(len(s.key_objects) for s in build.samples)
        metrics[f"{source}_key_objects_per_frame"] = n_key / n if n else 0.0
        metrics[f"{source}_seconds"] = seconds
        metrics[f"{source}_samples_per_s"] = n / seconds if seconds > 0 else 0.0
        metrics.update({k: float(v) for k, v in sorted(build.stats.items())})

    report = Path(params.common.reports_dir) / "build_data" / "metrics.json"
    report.parent.mkdir(parents=True, exist_ok=True)
    write_metrics(report, metrics)
    with start_run(params.tracking, "build_data", {"build_data": to_dict(cfg), "common": to_dict(params.common)}) as t:
        t.log_metrics(metrics)
    return metrics


if __name__ == "__main__":
    main(load_params())
