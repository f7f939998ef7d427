"""dataset_report: the P3 dataset statistics of the paper's appendix, as markdown tables and PNG plots.

The paper's numbers are shown beside ours only for real data: ``dataset_report.paper_column: auto`` treats the
data as real when ``build_data.nuscenes_version`` is an official nuScenes version (the paper-scale profile switches
both roots together); ``on`` / ``off`` force it.

Reads:  ${common.data_dir}/p3/{nuscenes,navsim}/samples.parquet
Writes: reports/dataset_report/{dataset_report.md,nuscenes.png,navsim.png,metrics.json}
Run:    python -m stages.dataset_report
"""

from __future__ import annotations

import json
from pathlib import Path

from autodrive_p3.atomic import write_text
from autodrive_p3.config import Params, load_params, to_dict
from autodrive_p3.data.report import markdown, plot, tables
from autodrive_p3.data.store import read_samples
from autodrive_p3.tracking import start_run, write_metrics

OFFICIAL_NUSCENES = ("v1.0-trainval", "v1.0-test", "v1.0-mini")


def main(params: Params) -> dict[str, float]:
    cfg = params.dataset_report
    out = Path(params.common.reports_dir) / "dataset_report"
    out.mkdir(parents=True, exist_ok=True)
    real = {"on": True, "off": False}.get(cfg.paper_column, params.build_data.nuscenes_version in OFFICIAL_NUSCENES)
    parts, metrics = (
        ["# P3 dataset report\n", f"Paper numbers shown: {'yes' if real else 'no (synthetic data)'}.\n"],
        {},
    )
    for source in ("nuscenes", "navsim"):
        samples = read_samples(Path(params.common.data_dir) / "p3" / source / "samples.parquet")
        t = tables(samples, cfg.near_m, cfg.middle_m)
        parts.append(markdown(source, t, real))
        plot(source, t, out / f"{source}.png")
        parts.append(f"![{source}]({source}.png)\n")
        metrics[f"{source}_frames"] = float(len(samples))
        metrics[f"{source}_key_objects_per_frame"] = float(t["objects_per_frame"]["average"])
        for c, n in t["commands"].items():
            metrics[f"{source}_command_{c}"] = float(n)
        write_text(out / f"{source}.json", json.dumps(t, indent=2) + "\n")
    write_text(out / "dataset_report.md", "\n".join(parts))
    write_metrics(out / "metrics.json", metrics)
    run_params = {"dataset_report": to_dict(cfg), "common": to_dict(params.common)}
    with start_run(params.tracking, "dataset_report", run_params) as t:
        t.log_metrics(metrics)
        t.log_artifact(out / "dataset_report.md")
    return metrics


if __name__ == "__main__":
    main(load_params())
