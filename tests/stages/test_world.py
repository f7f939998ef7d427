"""Stage `world` on a tiny config: both datasets, the metrics file, an MLflow run."""

from __future__ import annotations

import dataclasses
import json

from autodrive_p3.config import load_params
from autodrive_p3.tracking import split_timings
from stages.world import main
from tests.unit.world.conftest import tiny_world_config


def test_world_stage_writes_both_datasets_and_metrics(tmp_path, monkeypatch, repo_root):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    params = load_params(repo_root / "params.yaml")
    cfg = tiny_world_config(repo_root)
    one = {"scenes": 1, "test_fraction": 0.0}
    cfg = dataclasses.replace(
        cfg, nuscenes=dataclasses.replace(cfg.nuscenes, **one), navsim=dataclasses.replace(cfg.navsim, **one)
    )
    common = dataclasses.replace(params.common, data_dir=str(tmp_path / "data"), reports_dir=str(tmp_path / "rep"))
    metrics = main(dataclasses.replace(params, common=common, world=cfg))
    world = tmp_path / "data" / "world"
    assert (world / "nuscenes" / cfg.version / "sample.json").exists()
    assert len(list((world / "navsim" / "navsim_logs" / "trainval").glob("*.pkl"))) == 1
    assert json.loads((tmp_path / "rep" / "world" / "metrics.json").read_text()) == split_timings(metrics)[0]
    assert metrics["nuscenes_scenes"] == 1 and metrics["navsim_metric_cases"] == 1
