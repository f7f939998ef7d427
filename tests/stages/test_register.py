"""register stage, the registry CLI and loading by alias: against sqlite and a real `mlflow server` on 127.0.0.1.

The evaluated "models" are real policy folders (the tiny base model, told apart by one extra file) whose answers
are a real evaluate run's baselines: ``gt`` (perfect plans) and ``constant_velocity`` (worse), so the gates have
a known outcome: a gt-like challenger beats a constant-velocity-like champion, the reverse fails.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from autodrive_p3 import cli
from autodrive_p3.policy.trained_mode import write_trained_mode
from autodrive_p3.registry import RegistryError, connect, get_version, resolve_model, rollback
from autodrive_p3.tracking import start_run
from stages import base_model, evaluate, register
from tests.factories import tmp_params, write_eval_fixture, write_fixture

NAME = "autodrive-p3-nuscenes-fast"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def mlflow_server(tmp_path_factory):
    """A real MLflow tracking server (sqlite backend store, served artifacts) on a free port; killed at teardown."""
    root = tmp_path_factory.mktemp("mlflow-server")
    port = _free_port()
    cmd = [
        sys.executable, "-m", "mlflow", "server", "--host", "127.0.0.1", "--port", str(port), "--workers", "1",
        "--backend-store-uri", f"sqlite:///{root}/server.db", "--artifacts-destination", str(root / "artifacts"),
    ]  # fmt: skip
    env = {**os.environ, "MLFLOW_ENABLE_TELEMETRY": "false"}
    log = open(root / "log", "w")  # noqa: SIM115 - open for the server's lifetime
    # its own process group: the server starts job-runner children, killed with it at teardown
    proc = subprocess.Popen(cmd, cwd=root, env=env, stdout=subprocess.DEVNULL, stderr=log, start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 120
    while True:
        try:
            with urllib.request.urlopen(f"{url}/health", timeout=2) as r:
                if r.status == 200:
                    break
        except OSError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            os.killpg(proc.pid, signal.SIGKILL)
            pytest.fail(f"mlflow server did not start: {(root / 'log').read_text()[-2000:]}")
        time.sleep(0.5)
    yield url
    os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    log.close()


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    """A tiny base model folder and a real evaluate run of the gt and constant_velocity baselines (built once)."""
    root = tmp_path_factory.mktemp("evaluated")
    mp = pytest.MonkeyPatch()
    params = tmp_params(root, mp)
    write_fixture(root, n_train=3, n_test=4)
    write_eval_fixture(root)
    base_model.main(params)
    ev = dataclasses.replace(params.evaluate, models=("constant_velocity", "gt"))
    evaluate.main(dataclasses.replace(params, evaluate=ev))
    mp.undo()
    return root


def _world(evaluated: Path, tmp_path: Path, monkeypatch, uri: str):
    """A run folder with the evaluated fixture; ``answers(model, like)`` makes ``model`` a folder answering as the
    baseline ``like`` in reports/evaluate (metrics and predictions)."""
    for sub in ("data", "models", "reports"):
        shutil.copytree(evaluated / sub, tmp_path / sub)
    params = tmp_params(tmp_path, monkeypatch)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    metrics_file = tmp_path / "reports/evaluate/metrics.json"

    def answers(model: str, like: str, tag: str) -> None:
        folder = tmp_path / "models" / model
        shutil.rmtree(folder, ignore_errors=True)
        shutil.copytree(tmp_path / "models/base", folder)
        (folder / "p3_fixture.json").write_text(json.dumps({"tag": tag}))  # a distinct folder: a new version
        for where in (tmp_path / "reports/evaluate", tmp_path / "reports/evaluate/predictions"):
            shutil.rmtree(where / model, ignore_errors=True)
            shutil.copytree(where / like, where / model)  # its metrics, and its answers (predictions_path)
        metrics = json.loads(metrics_file.read_text())
        metrics[model] = metrics[like]
        metrics_file.write_text(json.dumps(metrics))

    def run(*models: str, **policy):
        # the evaluate run these answers came from, logged as the stage logs it (metrics <model>/<bench>/<key>,
        # <model>@<mode> as <model>:<mode>); policy: register params overrides
        with start_run(params.tracking, "evaluate", {}) as t:
            for m, per in json.loads(metrics_file.read_text()).items():
                for b, values in per.items():
                    if isinstance(values, dict):
                        prefix = m.replace("@", ":")
                        t.log_metrics({f"{prefix}/{b}/{k}": v for k, v in values.items() if v is not None})
        ev = dataclasses.replace(params.evaluate, models=(*models, "constant_velocity", "gt"))
        reg = dataclasses.replace(params.register, **policy)
        register.main(dataclasses.replace(params, evaluate=ev, register=reg))
        return json.loads((tmp_path / "reports/register/decision.json").read_text())

    return params, answers, run


def _outcomes(decision: dict, name: str = NAME) -> dict[str, str]:
    return {c["model"]: c["outcome"] for c in decision["registered_models"][name]["candidates"]}


# the server variant is slow (~40 s to start a server on 2 shared cores, ~60 s of HTTP round trips)
@pytest.mark.parametrize("store", ["sqlite", pytest.param("server", marks=pytest.mark.slow)])
def test_register_gates_and_aliases(store, evaluated, tmp_path, monkeypatch, request):
    uri = f"sqlite:///{tmp_path}/mlflow.db" if store == "sqlite" else request.getfixturevalue("mlflow_server")
    params, answers, run = _world(evaluated, tmp_path, monkeypatch, uri)
    client = connect(uri)

    # first run: no champion, no baselines configured -> the constant-velocity-like sft passes and is promoted
    answers("sft", "constant_velocity", "sft-1")
    d1 = run("sft")
    assert _outcomes(d1) == {"sft": "promoted"}
    assert d1["registered_models"][NAME]["aliases"] == {"champion": "1"}
    v1 = get_version(client, NAME, "@champion")
    assert v1.tags["p3.model"] == "sft" and v1.tags["p3.gate"] == "passed" and v1.tags["p3.benchmark"] == "nuscenes"
    assert {"git_commit", "dvc_lock_sha256", "p3.params_sha256", "p3.source_run", "p3.evaluate_run"} <= set(v1.tags)
    assert float(v1.tags["metric.stp3/l2_avg"]) > 0
    assert v1.tags["p3.evaluate_run"]  # the evaluate run was found, and names the version it scored
    eval_run = client.get_run(v1.tags["p3.evaluate_run"])
    assert eval_run.data.tags["p3.registered/sft/nuscenes"] == f"{NAME}/1"

    # a gt-like GRPO model wins L2 with a CI above 0 -> champion; sft (the same folder: no new version) -> previous
    answers("grpo/p3", "gt", "grpo-1")
    d2 = run("sft", "grpo/p3")
    assert _outcomes(d2) == {"sft": "champion (unchanged)", "grpo/p3": "promoted"}
    win = d2["registered_models"][NAME]["candidates"][1]["decision"]["gates"]["champion"]["checks"][0]
    assert win["metric"] == "stp3/l2_avg" and win["kind"] == "win" and win["ci95"][0] > 0
    assert d2["registered_models"][NAME]["aliases"] == {"champion": "2", "previous": "1"}

    # a constant-velocity-like challenger loses to the gt-like champion -> challenger, champion unchanged
    answers("grpo/p3", "constant_velocity", "grpo-2")
    d3 = run("grpo/p3")
    assert _outcomes(d3) == {"grpo/p3": "challenger"}
    gate = d3["registered_models"][NAME]["candidates"][0]["decision"]["gates"]["champion"]
    assert not gate["passed"] and gate["checks"][0]["ci95"][0] < 0
    assert d3["registered_models"][NAME]["aliases"] == {"champion": "2", "previous": "1", "challenger": "3"}
    assert json.loads((tmp_path / "reports/register/metrics.json").read_text())["challengers"] == 2  # both benchmarks

    # rollback: champion back to previous; then nothing more to roll back to
    assert rollback(client, NAME) == {"from": "2", "to": "1"}
    with pytest.raises(RegistryError, match="no previous champion"):
        rollback(client, NAME)

    # loading by alias: the champion's files, downloaded once, load as a policy
    from autodrive_p3.policy.model import load_policy

    got = resolve_model(f"models:/{NAME}@champion", tmp_path / "models", uri)
    assert got.version == "1" and got.model == "sft"
    assert (got.path / "p3_fixture.json").read_text() == json.dumps({"tag": "sft-1"})
    load_policy(got.path)


def test_every_scored_mode_is_registered(evaluated, tmp_path, monkeypatch):
    """A folder trained for both modes is scored as ``sft`` (fast) and ``sft@detailed``: each pair is a version of
    its own registered model (only the first mode was registered), tagged with that mode's metrics."""
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    params, answers, run = _world(evaluated, tmp_path, monkeypatch, uri)
    answers("sft", "constant_velocity", "sft-dual")
    write_trained_mode(tmp_path / "models/sft", ["fast", "detailed"], "sft.mode")
    for where in (tmp_path / "reports/evaluate", tmp_path / "reports/evaluate/predictions"):  # detailed: gt-like
        shutil.copytree(where / "gt", where / "sft@detailed")
    metrics_file = tmp_path / "reports/evaluate/metrics.json"
    metrics = json.loads(metrics_file.read_text())
    metrics_file.write_text(json.dumps({**metrics, "sft@detailed": metrics["gt"]}))
    decision = run("sft")
    names = {f"autodrive-p3-{b}-{m}" for b in ("nuscenes", "navsim") for m in ("fast", "detailed")}
    assert set(decision["registered_models"]) == names
    client = connect(uri)
    fast = get_version(client, "autodrive-p3-nuscenes-fast", "@champion")
    detailed = get_version(client, "autodrive-p3-nuscenes-detailed", "@champion")
    assert (fast.tags["p3.mode"], detailed.tags["p3.mode"]) == ("fast", "detailed")
    assert fast.tags["p3.model"] == detailed.tags["p3.model"] == "sft"
    assert float(detailed.tags["metric.stp3/l2_avg"]) == metrics["gt"]["nuscenes"]["stp3/l2_avg"]
    assert float(fast.tags["metric.stp3/l2_avg"]) == metrics["constant_velocity"]["nuscenes"]["stp3/l2_avg"]
    eval_run = client.get_run(detailed.tags["p3.evaluate_run"])  # found, though MLflow names it sft:detailed
    assert eval_run.data.tags["p3.registered/sft:detailed/nuscenes"] == "autodrive-p3-nuscenes-detailed/1"
    assert eval_run.data.tags["p3.registered/sft/nuscenes"] == "autodrive-p3-nuscenes-fast/1"


def test_baseline_gates(evaluated, tmp_path, monkeypatch):
    """register.baselines, gated on the evaluate stage's per-sample scores of the baselines. Advisory: the failed
    check is recorded and does not decide. Required: a candidate that does not beat constant velocity (answering as
    it) is a challenger even with no champion; one that does (gt-like) is promoted."""
    _, answers, run = _world(evaluated, tmp_path, monkeypatch, f"sqlite:///{tmp_path}/advisory.db")
    nus = "autodrive-p3-nuscenes-fast"
    answers("sft", "constant_velocity", "cv-like")
    d0 = run("sft", baselines=("constant_velocity", "ego_mlp"), baseline_gate="advisory")
    assert _outcomes(d0, nus) == {"sft": "promoted"}
    decision = d0["registered_models"][nus]["candidates"][0]["decision"]
    assert decision["advisory"] == ["constant_velocity"]
    assert (
        not decision["gates"]["constant_velocity"]["passed"] and not decision["gates"]["constant_velocity"]["blocking"]
    )
    assert d0["baselines_not_evaluated"] == ["ego_mlp"]  # not in this run's evaluate.models: left out, said so

    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path}/required.db")  # a fresh registry
    required = {"baselines": ("constant_velocity",), "baseline_gate": "required"}
    d1 = run("sft", **required)
    assert _outcomes(d1, nus) == {"sft": "challenger"}
    assert "champion" not in d1["registered_models"][nus]["aliases"]
    gate = d1["registered_models"][nus]["candidates"][0]["decision"]["gates"]["constant_velocity"]
    assert not gate["passed"] and gate["blocking"]
    win = gate["checks"][0]  # the same answers: no improvement, the interval does not clear 0
    assert win["metric"] == "stp3/l2_avg" and win["kind"] == "win" and win["ci95"][0] <= 0
    assert {c["metric"] for c in gate["checks"]} >= {"unparsable_rate", "uniad/l2_avg", "stp3/collision_avg"}
    navsim = d1["registered_models"]["autodrive-p3-navsim-fast"]["candidates"][0]["decision"]["gates"]
    assert navsim["constant_velocity"]["checks"][0]["metric"] == "pdms_v1"  # PDMS wins, EPDMS a margin
    assert "epdms_v2" in {c["metric"] for c in navsim["constant_velocity"]["checks"]}

    answers("grpo/p3", "gt", "gt-like")
    d2 = run("grpo/p3", **required)
    assert _outcomes(d2, nus) == {"grpo/p3": "promoted"}
    beat = d2["registered_models"][nus]["candidates"][0]["decision"]["gates"]["constant_velocity"]
    assert beat["passed"] and beat["blocking"] and beat["checks"][0]["ci95"][0] > 0
    with pytest.raises(ValueError, match="register.baselines: 'ego_mlp' is required"):
        run("sft", baselines=("ego_mlp",), baseline_gate="required")


def test_registry_cli(evaluated, tmp_path, monkeypatch, capsys):
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    params, answers, run = _world(evaluated, tmp_path, monkeypatch, uri)
    params_file = Path(__file__).resolve().parents[2] / "params.yaml"
    p = ["--params", str(params_file)]

    assert cli.main(["registry", "show", "nope", *p]) == 1
    assert "registered model 'nope' not found" in capsys.readouterr().err
    answers("sft", "gt", "sft-1")
    run("sft")
    answers("grpo/p3", "constant_velocity", "grpo-1")
    run("grpo/p3")  # loses: challenger
    capsys.readouterr()
    assert cli.main(["registry", "list", *p]) == 0
    out = capsys.readouterr().out
    assert f"{NAME}  aliases: @challenger=2, @champion=1" in out and "grpo/p3" in out
    assert cli.main(["registry", "show", NAME, "7", *p]) == 1
    assert f"{NAME}: version 7 does not exist (versions: [1, 2])" in capsys.readouterr().err
    assert cli.main(["registry", "show", NAME, "@challenger", *p]) == 0
    assert json.loads(capsys.readouterr().out)["tags"]["p3.model"] == "grpo/p3"
    # promote behind the gates fails (the stored evidence is re-gated); --force moves the aliases
    assert cli.main(["registry", "promote", NAME, "2", *p]) == 1
    assert "failed the promotion gates" in capsys.readouterr().err
    assert cli.main(["registry", "promote", NAME, "2", "--force", *p]) == 0
    capsys.readouterr()
    client = connect(uri)
    assert str(get_version(client, NAME, "@champion").version) == "2"
    assert str(get_version(client, NAME, "@previous").version) == "1"
    assert cli.main(["registry", "rollback", NAME, *p]) == 0
    assert f"{NAME}: @champion 2 -> 1" in capsys.readouterr().out
    assert cli.main(["registry", "rollback", NAME, *p]) == 1
    assert "no previous champion" in capsys.readouterr().err


def test_no_champion_and_bad_references(tmp_path):
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = connect(uri)
    client.create_registered_model(NAME)
    with pytest.raises(RegistryError, match="no champion yet"):
        resolve_model(f"models:/{NAME}@champion", tmp_path, uri)
    with pytest.raises(RegistryError, match="expected models:/<name>@<alias>"):
        resolve_model("models:/just-a-name", tmp_path, uri)
    with pytest.raises(RegistryError, match="no champion yet, nothing to roll back"):
        rollback(client, NAME)
    assert resolve_model("grpo/p3", tmp_path / "models", uri).path == tmp_path / "models" / "grpo/p3"


def test_evaluate_scores_a_version_by_alias(evaluated, tmp_path, monkeypatch):
    """evaluate.models accepts models:/<name>@champion: the run is tagged with the version, reports go to
    registry/<name>/champion/, and the openai backend is built for a served alias."""
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    params, answers, run = _world(evaluated, tmp_path, monkeypatch, uri)
    answers("sft", "gt", "sft-1")
    run("sft")
    ref = f"models:/{NAME}@champion"
    generation = dataclasses.replace(params.evaluate.generation, max_new_tokens=4)
    ev = dataclasses.replace(params.evaluate, models=(ref,), benchmarks=("nuscenes",), generation=generation)
    evaluate.main(dataclasses.replace(params, evaluate=ev))
    report = json.loads((tmp_path / "reports/evaluate/metrics.json").read_text())
    assert ref in report
    assert (tmp_path / f"reports/evaluate/predictions/registry/{NAME}/champion/nuscenes.parquet").is_file()
    client = connect(uri)
    experiment = client.get_experiment_by_name(params.tracking.experiment).experiment_id
    runs = client.search_runs(
        [experiment], "attributes.run_name = 'evaluate'", order_by=["start_time DESC"], max_results=1
    )
    assert runs[0].data.tags[f"p3.scored/{NAME}"] == "1"
    # the run carries the GRPO and reward params of what it scored (sweep points compare in MLflow)
    assert {"grpo.trainer.beta", "rewards.weights.planning"} <= set(runs[0].data.params)
    openai = dataclasses.replace(generation, backend="openai")
    served = dataclasses.replace(params, evaluate=dataclasses.replace(ev, generation=openai))
    from autodrive_p3.evaluation.run import make_policy, resolve_model

    name, folder = resolve_model(ref, params.common.models_dir, params.tracking.uri)  # the one resolver
    policy = make_policy(name, folder, served, {})  # both backends take the downloaded version
    assert policy.name == "openai"
    with pytest.raises(RegistryError, match="no version has the alias 'nope'"):
        resolve_model(f"models:/{NAME}@nope", params.common.models_dir, params.tracking.uri)
