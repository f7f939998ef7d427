"""Tracking against a real sqlite MLflow store: log, register a model version, set and read an alias."""

from __future__ import annotations

import mlflow
import pytest

from autodrive_p3.config import TrackingConfig
from autodrive_p3.tracking import MlflowTracker, NullTracker, provenance, resolve_uri


@pytest.fixture
def cfg(tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    return TrackingConfig(uri=f"sqlite:///{tmp_path}/mlflow.db", experiment="test-exp", registered_model="m")


def test_log_register_alias(cfg, tmp_path):
    model_dir = tmp_path / "model"
    model_dir.mkdir()
    (model_dir / "config.json").write_text("{}")
    with MlflowTracker(cfg, "unit") as t:
        t.log_params({"sft": {"lr": 2e-5, "epochs": 1}})
        t.log_metrics({"loss": 2.0}, step=0)
        t.log_metrics({"loss": 1.0}, step=1)
        t.log_artifact(model_dir, "model")
        v1 = t.register_model("p3-policy", "model")
        v2 = t.register_model("p3-policy", "model")  # an existing name gets a new version, not an error
        t.set_alias("p3-policy", "champion", v1)
        assert t.get_alias("p3-policy", "champion") == v1
        t.set_alias("p3-policy", "champion", v2)
        assert t.get_alias("p3-policy", "champion") == v2 == "2"
        run_id = t.run_id

    client = mlflow.MlflowClient(cfg.uri)
    run = client.get_run(run_id)
    assert run.info.status == "FINISHED"
    assert run.data.params["sft.lr"] == "2e-05"
    assert [m.value for m in client.get_metric_history(run_id, "loss")] == [2.0, 1.0]
    assert "git_commit" in run.data.tags and "dvc_lock_sha256" in run.data.tags
    assert [a.path for a in client.list_artifacts(run_id, "model")] == ["model/config.json"]


def test_failed_block_marks_run_failed(cfg):
    with pytest.raises(RuntimeError), MlflowTracker(cfg, "boom") as t:
        raise RuntimeError("stage crashed")
    assert mlflow.MlflowClient(cfg.uri).get_run(t.run_id).info.status == "FAILED"


def test_env_uri_wins_and_relative_sqlite_is_rooted(tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    assert resolve_uri("sqlite:///mlruns/x.db", root=tmp_path) == f"sqlite:///{tmp_path}/mlruns/x.db"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "http://127.0.0.1:5000")
    assert resolve_uri("sqlite:///mlruns/x.db", root=tmp_path) == "http://127.0.0.1:5000"


def test_provenance_reads_dvc_lock(tmp_path):
    (tmp_path / "dvc.lock").write_text("schema: '2.0'\n")
    tags = provenance(tmp_path)
    assert len(tags["dvc_lock_sha256"]) == 64


def test_null_tracker_keeps_what_it_was_given():
    t = NullTracker()
    t.log_params({"a": {"b": 1}})
    t.log_metrics({"x": 0.5}, step=3)
    assert t.params == {"a.b": 1} and t.metrics == [(3, {"x": 0.5})]


def test_write_metrics_is_atomic_and_sorted(tmp_path):
    from autodrive_p3.tracking import write_metrics

    path = tmp_path / "reports" / "x" / "metrics.json"
    write_metrics(path, {"b": 1.0, "a": 2.0})
    assert path.read_text() == '{\n  "a": 2.0,\n  "b": 1.0\n}\n'
    write_metrics(path, {"a": 3.0})  # replaces, leaves no temp file beside it
    assert path.read_text() == '{\n  "a": 3.0\n}\n' and [p.name for p in path.parent.iterdir()] == ["metrics.json"]
