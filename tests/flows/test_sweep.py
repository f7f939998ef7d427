"""flows.sweep: each point's `dvc exp run` logs into the repository's own MLflow store."""

from __future__ import annotations

import logging
from pathlib import Path

import flows.sweep as sweep

ROOT = Path(__file__).resolve().parents[2]


def test_point_env_pins_the_repository_store():
    # params.yaml's relative sqlite uri, resolved against this repository (inside `--temp` the nearest dvc.yaml is
    # the temporary copy's, whose store is deleted with it)
    env = sweep.point_env(ROOT, environ={"PATH": "/bin"})
    assert env["MLFLOW_TRACKING_URI"] == f"sqlite:///{ROOT / 'mlruns' / 'mlflow.db'}"
    assert env["PATH"] == "/bin"
    # a tracking server already chosen is kept
    env = sweep.point_env(ROOT, environ={"MLFLOW_TRACKING_URI": "http://127.0.0.1:5000"})
    assert env["MLFLOW_TRACKING_URI"] == "http://127.0.0.1:5000"


def test_run_point_passes_the_store_to_dvc(monkeypatch):
    seen = {}

    class Done:
        returncode, stdout, stderr = 0, "", ""

    def fake_run(cmd, cwd, capture_output, text, env):
        seen.update(cmd=cmd, env=env)
        return Done()

    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.setattr(sweep.subprocess, "run", fake_run)
    monkeypatch.setattr(sweep, "get_run_logger", lambda: logging.getLogger("sweep-test"))
    point = sweep.sweep_points(weights=[(1, 1, 1, 7)], betas=[])[0]
    assert sweep.run_point.fn(point, ROOT) == "grpo-w1-1-1-7"
    assert seen["cmd"][2:6] == ["dvc", "exp", "run", "--temp"]
    assert seen["env"]["MLFLOW_TRACKING_URI"] == f"sqlite:///{ROOT / 'mlruns' / 'mlflow.db'}"
