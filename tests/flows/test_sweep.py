"""flows.sweep: each point's `dvc exp run` logs into the repository's own MLflow store."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pytest

import flows.sweep as sweep

ROOT = Path(__file__).resolve().parents[2]


def test_point_env_pins_the_repository_store(monkeypatch):
    # this process's own MLFLOW_TRACKING_URI (mlflow.set_tracking_uri sets it) is not the point's environment
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "sqlite:////elsewhere/mlflow.db")
    # params.yaml's relative sqlite uri, resolved against this repository (inside `--temp` the nearest dvc.yaml is
    # the temporary copy's, whose store is deleted with it)
    env = sweep.point_env(ROOT, environ={"PATH": "/bin"})
    assert env["MLFLOW_TRACKING_URI"] == f"sqlite:///{ROOT / 'mlruns' / 'mlflow.db'}"
    assert env["PATH"] == "/bin"
    # a tracking server already chosen is kept
    env = sweep.point_env(ROOT, environ={"MLFLOW_TRACKING_URI": "http://127.0.0.1:5000"})
    assert env["MLFLOW_TRACKING_URI"] == "http://127.0.0.1:5000"


def test_run_point_passes_the_store_to_dvc_and_keeps_its_output(monkeypatch, tmp_path):
    seen = {}
    returncode = 0

    def fake_run(cmd, cwd, stdout, stderr, text, env):
        seen.update(cmd=cmd, env=env)
        # what a failed GRPO point printed: tqdm redraws after the traceback filled the old 4,000-character tail
        stdout.write("Traceback (most recent call last):\nSettingsError: grpo.trainer.save_strategy: False\n")
        stdout.write("".join(f"\r 50%|#####     | {i}/2 [00:18<00:18, 1.06it/s]" for i in range(300)) + "\n")

        class Done:
            pass

        Done.returncode = returncode
        return Done()

    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.setattr(sweep.subprocess, "run", fake_run)
    monkeypatch.setattr(sweep, "get_run_logger", lambda: logging.getLogger("sweep-test"))
    monkeypatch.setattr(sweep, "point_env", lambda root: {"MLFLOW_TRACKING_URI": "sqlite:////x/mlflow.db"})
    point = sweep.sweep_points(weights=[(1, 1, 1, 7)], betas=[])[0]
    assert sweep.run_point.fn(point, tmp_path) == "grpo-w1-1-1-7"
    assert seen["cmd"][2:6] == ["dvc", "exp", "run", "--temp"]
    assert seen["env"]["MLFLOW_TRACKING_URI"] == "sqlite:////x/mlflow.db"
    log = tmp_path / "logs" / "sweep" / "grpo-w1-1-1-7.log"
    assert "SettingsError" in log.read_text()
    returncode = 255
    with pytest.raises(RuntimeError) as e:
        sweep.run_point.fn(point, tmp_path)
    assert f"whole output: {log}" in str(e.value) and "SettingsError: grpo.trainer.save_strategy" in str(e.value)
    assert "it/s]" not in str(e.value)


def test_run_point_uses_the_repository_store(monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    assert sweep.point_env(ROOT)["MLFLOW_TRACKING_URI"] == f"sqlite:///{ROOT / 'mlruns' / 'mlflow.db'}"


def _log(client, exp_id, name, params, metrics, tags=None, kl=()):
    run = client.create_run(exp_id, run_name=name, tags=tags or {})
    for k, v in params.items():
        client.log_param(run.info.run_id, k, v)
    for k, v in metrics.items():
        client.log_metric(run.info.run_id, k, v)
    for step, v in enumerate(kl):
        client.log_metric(run.info.run_id, "kl", v, step=step)
    client.set_terminated(run.info.run_id)
    return run.info.run_id


def test_summary_rows_come_from_the_runs(tmp_path, monkeypatch):
    import mlflow

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = mlflow.MlflowClient(uri)
    exp_id = client.create_experiment("sweep", artifact_location=(tmp_path / "art").as_uri())
    weights = {f"rewards.weights.{c}": str(x) for c, x in zip(sweep.COMPONENTS, (1.0, 1.0, 1.0, 7.0), strict=True)}
    w1117 = {**weights, "grpo.trainer.beta": "0.01"}
    beta0 = {**w1117, "rewards.weights.perception": "2.0", "rewards.weights.prediction": "2.0"}
    beta0.update({"rewards.weights.planning": "5.0", "grpo.trainer.beta": "0.0"})
    tag = {"p3.dvc_experiment": "grpo-w1-1-1-7"}
    _log(client, exp_id, "grpo-p3", w1117, {"final/after/planning": 0.9}, tag, kl=[0.001, 0.02, 0.005])
    _log(client, exp_id, "grpo-p3", w1117, {"final/after/planning": 0.3}, tag, kl=[0.5])  # a later rerun wins
    _log(client, exp_id, "evaluate", w1117, {"grpo/p3/nuscenes/stp3/l2_avg": 1.5, "sft/nuscenes/stp3/l2_avg": 9}, tag)
    # a run made before the experiment tag: named from its logged weights and beta; its evaluate did not run
    _log(client, exp_id, "grpo-p3", beta0, {"final/before/format": 0.5, "final/after/format": 0.75}, kl=[0.2])
    _log(client, exp_id, "register", beta0, {})  # other stages' runs are not rows

    rows = sweep.point_rows(uri, "sweep")
    assert [r["point"] for r in rows] == ["grpo-w1-1-1-7", "w1-2-2-5-beta0"]
    w, b = rows
    assert w["weights"] == [1.0, 1.0, 1.0, 7.0] and w["beta"] == 0.01
    assert w["peak_kl"] == 0.5 and w["held_out/planning"] == [None, 0.3]
    assert w["nuscenes/stp3/l2_avg"] == 1.5  # grpo/p3's, not sft's
    assert b["held_out/format"] == [0.5, 0.75] and b["peak_kl"] == 0.2 and b["evaluate_run"] is None
    table = sweep.summary_markdown(rows, uri, "sweep")
    assert "| grpo-w1-1-1-7 | 1:1:1:7 | 0.01 | 0.5 | not run -> not run |" in table
    assert "| w1-2-2-5-beta0 | 1:2:2:5 | 0 | 0.2 | 0.5 -> 0.75 |" in table
    assert table.rstrip().endswith("not run |")  # its test metrics: no evaluate run

    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    (tmp_path / "repo").mkdir()
    written = sweep.summarize("sweep", root=tmp_path / "repo")
    assert written.read_text() == table
    assert [p["point"] for p in json.loads((written.parent / "summary.json").read_text())["points"]] == [
        "grpo-w1-1-1-7",
        "w1-2-2-5-beta0",
    ]
    with pytest.raises(SystemExit, match="no MLflow experiment 'absent'"):
        sweep.point_rows(uri, "absent")


def test_flows_allow_a_slow_ephemeral_prefect_server():
    import os
    import subprocess
    import sys

    code = (
        "import flows.sweep\n"
        "from prefect.settings import PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS as s\n"
        "print(s.value())"
    )
    env = {k: v for k, v in os.environ.items() if k != "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS"}
    for value, expected in ((None, "120"), ("7", "7")):  # Prefect's own default is 20 s; a user's value is kept
        if value:
            env["PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS"] = value
        out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)
        assert out.stdout.strip() == expected, out.stderr[-2000:]


def test_only_runs_the_named_points_and_names_an_unknown_one():
    points = sweep.sweep_points(committed=((1, 2, 2, 5), 0.01))
    picked = sweep.select_points(points, ["grpo-beta0", "grpo-w1-1-1-7"])
    assert [p[4] for p in picked] == ["grpo-w1-1-1-7", "grpo-beta0"]  # the sweep's order
    assert sweep.select_points(points, None) == points
    with pytest.raises(SystemExit, match=r"unknown point\(s\) \['grpo-beta9'\]"):
        sweep.select_points(points, ["grpo-beta9"])


def test_the_committed_point_names_grpo_and_every_stage_after_it():
    """The committed point reruns GRPO and what follows it as explicit targets (`--single-item --force`): inside
    `--temp` DVC checks out only the targets and their dependencies, and with `--force --downstream grpo` evaluate's
    input models/adaptive (not upstream of GRPO) was missing in the copy."""
    (point,) = [p for p in sweep.sweep_points(committed=sweep.committed_point()) if "--force" in p]
    targets = point[point.index("--force") + 1 :]
    assert point[point.index("--force") - 1] == "--single-item"
    assert targets == sweep.downstream_of("grpo")
    assert targets[0] == "grpo" and {"evaluate", "register", "report", "closed_loop", "distill@fast"} <= set(targets)
    assert targets.index("evaluate") < targets.index("register") < targets.index("report")
    assert not {"world", "build_data", "sft", "adaptive"} & set(targets)  # upstream / beside it: from the cache
