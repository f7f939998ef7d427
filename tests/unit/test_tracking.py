"""Tracking against a real sqlite MLflow store: log, register a model version, set and read an alias."""

from __future__ import annotations

import mlflow
import pytest

from autodrive_p3.config import TrackingConfig
from autodrive_p3.tracking import MlflowTracker, NullTracker, project_root, provenance, resolve_uri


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


def test_provenance_reads_dvc_lock(tmp_path, monkeypatch):
    monkeypatch.delenv("DVC_EXP_NAME", raising=False)
    (tmp_path / "dvc.lock").write_text("schema: '2.0'\n")
    tags = provenance(tmp_path)
    assert len(tags["dvc_lock_sha256"]) == 64
    assert "p3.dvc_experiment" not in tags
    # inside `dvc exp run` (DVC sets DVC_EXP_NAME): every run of the point carries the experiment's name
    monkeypatch.setenv("DVC_EXP_NAME", "grpo-beta0")
    assert provenance(tmp_path)["p3.dvc_experiment"] == "grpo-beta0"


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


def test_sigterm_marks_the_run_killed(cfg):
    import os
    import signal

    with pytest.raises(SystemExit) as exit_, MlflowTracker(cfg, "term") as t:
        os.kill(os.getpid(), signal.SIGTERM)
    assert exit_.value.code == 143
    run = mlflow.MlflowClient(cfg.uri).get_run(t.run_id)
    assert run.info.status == "KILLED" and run.data.tags["p3.interrupted"] == "_Terminated"
    assert signal.getsignal(signal.SIGTERM) is not None  # the previous handler is back


def test_a_sigkilled_run_is_marked_killed_and_linked_by_the_next_attempt(cfg):
    import subprocess

    client = mlflow.MlflowClient(cfg.uri)
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = MlflowTracker(cfg, "sft")  # never closed: what SIGKILL leaves behind
    client.set_tag(stale.run_id, "p3.pid", str(dead.pid))
    alive = MlflowTracker(cfg, "grpo-p3")  # another stage, still going: left alone
    with MlflowTracker(cfg, "sft") as t:
        assert client.get_run(stale.run_id).info.status == "KILLED"
    assert client.get_run(alive.run_id).info.status == "RUNNING"
    tags = client.get_run(stale.run_id).data.tags
    assert tags["p3.resumed_by"] == tags["p3.finished_run_id"] == t.run_id
    assert client.get_run(t.run_id).data.tags["p3.resumes"] == stale.run_id
    with MlflowTracker(cfg, "sft") as again:  # a finished run ends the chain: nothing to link
        assert again.predecessors == []
    busy = MlflowTracker(cfg, "sft")  # RUNNING under a live pid (this process): another attempt still going
    with MlflowTracker(cfg, "sft"):
        assert client.get_run(busy.run_id).info.status == "RUNNING"


def test_store_is_found_from_the_repository_being_run(tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    (tmp_path / "dvc.yaml").write_text("stages: {}\n")
    (tmp_path / "reports" / "sft").mkdir(parents=True)
    monkeypatch.chdir(tmp_path / "reports" / "sft")  # a stage run from a sub-folder of the repository
    assert project_root() == tmp_path
    assert resolve_uri("sqlite:///mlruns/x.db") == f"sqlite:///{tmp_path}/mlruns/x.db"
    outside = tmp_path.parent / f"{tmp_path.name}-no-dvc"
    outside.mkdir()
    monkeypatch.chdir(outside)
    assert resolve_uri("sqlite:///mlruns/x.db") == f"sqlite:///{outside}/mlruns/x.db"  # cwd, not site-packages


def test_two_first_writers_on_a_fresh_store_both_succeed(tmp_path, monkeypatch):
    import subprocess
    import sys

    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    code = (
        "import sys; from autodrive_p3.config import TrackingConfig; from autodrive_p3.tracking import MlflowTracker\n"
        f"cfg = TrackingConfig(uri='sqlite:///{tmp_path}/fresh.db', experiment='e', registered_model='m')\n"
        "with MlflowTracker(cfg, sys.argv[1]) as t: t.log_metrics({'x': 1.0})\n"
    )
    procs = [subprocess.Popen([sys.executable, "-c", code, f"w{i}"], stderr=subprocess.PIPE) for i in range(3)]
    errors = [p.communicate()[1].decode() for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], [e[-300:] for e in errors]
    assert len(mlflow.MlflowClient(f"sqlite:///{tmp_path}/fresh.db").search_runs(["1"])) == 3


def test_a_stage_whose_launcher_is_sigtermed_stops_and_is_marked_killed(cfg, tmp_path):
    """`dvc repro` SIGTERMed left its stage child running orphaned; the child now follows its parent."""
    import signal
    import subprocess
    import sys
    import time

    child = (
        "import time\nfrom autodrive_p3.config import TrackingConfig\n"
        "from autodrive_p3.tracking import MlflowTracker\n"
        f"cfg = TrackingConfig(uri={cfg.uri!r}, experiment='test-exp', registered_model='m')\n"
        f"with MlflowTracker(cfg, 'orphan') as t:\n"
        f"    open({str(tmp_path / 'ready')!r}, 'w').write(t.run_id)\n"
        "    time.sleep(60)\n"
    )
    launcher = f"import subprocess, sys, time; subprocess.Popen([sys.executable, '-c', {child!r}]); time.sleep(60)"
    parent = subprocess.Popen([sys.executable, "-c", launcher])
    deadline = time.time() + 60
    while not (tmp_path / "ready").exists() and time.time() < deadline:
        time.sleep(0.2)
    run_id = (tmp_path / "ready").read_text()
    parent.send_signal(signal.SIGTERM)  # dvc's default SIGTERM handling: it dies, the child is not told
    parent.wait()
    client = mlflow.MlflowClient(cfg.uri)
    while client.get_run(run_id).info.status == "RUNNING" and time.time() < deadline:
        time.sleep(0.2)
    assert client.get_run(run_id).info.status == "KILLED"


def test_experiments_are_training_experiments_so_the_ui_opens_on_the_runs(cfg):
    """MLflow 3's experiment type tag: ``custom_model_development`` ("Machine learning"), not GenAI; set on a store
    made before the tag, a value someone chose kept."""
    from autodrive_p3.tracking import EXPERIMENT_KIND

    with MlflowTracker(cfg, "unit"):
        pass
    client = mlflow.MlflowClient(cfg.uri)
    assert client.get_experiment_by_name(cfg.experiment).tags[EXPERIMENT_KIND] == "custom_model_development"
    old = client.create_experiment("made-before")  # no tag, as the stores of earlier runs
    chosen = client.create_experiment("chosen", tags={EXPERIMENT_KIND: "genai_development"})
    for name in ("made-before", "chosen"):
        with MlflowTracker(TrackingConfig(cfg.uri, name, "m"), "unit"):
            pass
    assert client.get_experiment(old).tags[EXPERIMENT_KIND] == "custom_model_development"
    assert client.get_experiment(chosen).tags[EXPERIMENT_KIND] == "genai_development"


def test_the_ui_url_opens_the_experiment_on_its_runs(cfg, tmp_path):
    from autodrive_p3.tracking import ui_url

    assert ui_url(cfg) == "http://127.0.0.1:5000/#/experiments?workflowType=machine_learning"  # no store yet
    assert not (tmp_path / "mlflow.db").exists()  # and none made by asking
    with MlflowTracker(cfg, "unit"):
        pass
    experiment_id = mlflow.MlflowClient(cfg.uri).get_experiment_by_name(cfg.experiment).experiment_id
    assert ui_url(cfg) == f"http://127.0.0.1:5000/#/experiments/{experiment_id}?workflowType=machine_learning"


def test_write_metrics_keeps_timings_out_of_the_dvc_metric_file(tmp_path):
    """Wall-clock figures go to timings.json (not tracked by DVC): a rerun with identical results writes an
    identical metrics.json, so dvc.lock does not change."""
    import json

    from autodrive_p3.tracking import write_metrics

    write_metrics(tmp_path / "metrics.json", {"steps": 2.0, "seconds": 1.5, "m": {"l2": 0.1, "hz": 3.0}})
    first = (tmp_path / "metrics.json").read_bytes()
    write_metrics(tmp_path / "metrics.json", {"steps": 2.0, "seconds": 9.9, "m": {"l2": 0.1, "hz": 0.5}})
    assert (tmp_path / "metrics.json").read_bytes() == first
    assert json.loads(first) == {"steps": 2.0, "m": {"l2": 0.1}}
    assert json.loads((tmp_path / "timings.json").read_text()) == {"seconds": 9.9, "m": {"hz": 0.5}}
    write_metrics(tmp_path / "all.json", {"x_seconds": 1.0})
    assert json.loads((tmp_path / "all_timings.json").read_text()) == {"x_seconds": 1.0}
