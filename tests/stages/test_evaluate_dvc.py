"""The evaluate stage under real DVC: every file it writes is declared in dvc.yaml, and the per-model predictions are
a cached output that ``dvc checkout`` restores (they were not outputs at all: a fresh clone had none)."""

from __future__ import annotations

import shutil
import sys

import yaml

from tests.e2e.test_repro import fresh_repo
from tests.factories import write_eval_fixture, write_fixture


def test_checkout_restores_the_predictions(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    run = fresh_repo(repo)
    shutil.rmtree(repo / "reports" / "evaluate")  # the committed reference figures: look at what this run writes
    write_fixture(repo, n_train=2, n_test=2)
    write_eval_fixture(repo)
    for bench in ("nuscenes", "navsim"):  # a dep of the stage (the detailed-mode budget); fast mode never reads it
        shutil.copy(repo / f"data/p3/{bench}/samples.parquet", repo / f"data/p3/{bench}/cot.parquet")
    for model in ("base", "sft", "grpo/p3", "distill/fast", "distill/detailed", "adaptive"):  # deps; baselines answer
        (repo / "models" / model).mkdir(parents=True)
        (repo / "models" / model / "config.json").write_text("{}")
    params = yaml.safe_load((repo / "params.yaml").read_text())
    params["evaluate"]["models"] = ["constant_velocity", "gt"]
    (repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))

    first = run(sys.executable, "-m", "dvc", "repro", "--single-item", "evaluate")
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    written = {p.relative_to(repo).as_posix() for p in (repo / "reports" / "evaluate").rglob("*") if p.is_file()}
    predictions = {p for p in written if p.startswith("reports/evaluate/predictions/")}
    assert predictions == {f"reports/evaluate/predictions/{m}/{b}.parquet" for m in params["evaluate"]["models"]
                           for b in ("nuscenes", "navsim")}  # fmt: skip
    per_model = {
        f"reports/evaluate/{m}/{b}/metrics.json" for m in ("constant_velocity", "gt") for b in ("nuscenes", "navsim")
    }
    dvc_own = {"reports/evaluate/.gitignore"}  # DVC keeps its cached output out of git
    # wall-clock files (timings, the runtime table) are neither DVC outputs nor committed: git ignores them
    clock = {p for p in written if p.endswith("timings.json") or p.endswith("runtime.md")}
    assert {"reports/evaluate/timings.json", "reports/evaluate/runtime.md"} <= clock
    ignored = run("git", "check-ignore", *sorted(clock))
    assert set(ignored.stdout.split()) == clock, ignored.stdout
    declared = {"reports/evaluate/metrics.json", "reports/evaluate/all_metrics.json"}
    assert written == predictions | per_model | declared | dvc_own | clock

    before = {p: (repo / p).read_bytes() for p in predictions}
    for p in predictions:
        (repo / p).unlink()
    checkout = run(sys.executable, "-m", "dvc", "checkout", "evaluate")
    assert checkout.returncode == 0, checkout.stderr[-3000:]
    assert {p: (repo / p).read_bytes() for p in predictions} == before
    again = run(sys.executable, "-m", "dvc", "repro", "--single-item", "evaluate")
    assert again.returncode == 0 and "Running stage" not in again.stdout, again.stdout[-3000:]


def test_checkout_after_a_failed_repro_restores_the_last_good_outputs(tmp_path):
    """P3-13: a rerun that scores two policies, then fails on the third (a broken model folder), leaves nothing
    half-written; ``dvc checkout`` (no --force) brings back every output byte for byte, the headline metrics
    (git-tracked, ``persist``) included, and the stage is up to date again once the params are restored."""
    repo = tmp_path / "repo"
    repo.mkdir()
    run = fresh_repo(repo)
    shutil.rmtree(repo / "reports" / "evaluate")
    write_fixture(repo, n_train=2, n_test=2)
    write_eval_fixture(repo)
    for bench in ("nuscenes", "navsim"):
        shutil.copy(repo / f"data/p3/{bench}/samples.parquet", repo / f"data/p3/{bench}/cot.parquet")
    # the stage's model deps must exist; config.json "{}": loading sft fails
    for model in ("base", "sft", "grpo/p3", "distill/fast", "distill/detailed", "adaptive"):
        (repo / "models" / model).mkdir(parents=True)
        (repo / "models" / model / "config.json").write_text("{}")
    params = yaml.safe_load((repo / "params.yaml").read_text())
    params["evaluate"]["models"] = ["constant_velocity", "gt"]
    (repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    good_params = (repo / "params.yaml").read_bytes()
    first = run(sys.executable, "-m", "dvc", "repro", "--single-item", "evaluate")
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]

    def files() -> dict[str, bytes]:
        root = repo / "reports" / "evaluate"
        return {
            p.relative_to(repo).as_posix(): p.read_bytes()
            for p in root.rglob("*")
            if p.is_file() and not p.name.endswith(("timings.json", "runtime.md"))  # wall clock, untracked
        }

    good = files()
    assert {"reports/evaluate/metrics.json", "reports/evaluate/all_metrics.json"} <= set(good)
    assert "reports/evaluate/predictions/gt/nuscenes.parquet" in good

    params["evaluate"]["max_samples"] = 1  # other figures for the two baselines it scores before failing
    params["evaluate"]["models"] = ["constant_velocity", "gt", "sft"]
    (repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    failed = run(sys.executable, "-m", "dvc", "repro", "--single-item", "evaluate")
    assert failed.returncode != 0, failed.stdout[-3000:]
    checkout = run(sys.executable, "-m", "dvc", "checkout", "evaluate")
    assert checkout.returncode == 0, checkout.stdout[-2000:] + checkout.stderr[-2000:]
    assert files() == good
    assert not list((repo / "reports" / "evaluate").glob(".*tmp*")), "a staging folder was left behind"
    (repo / "params.yaml").write_bytes(good_params)
    status = run(sys.executable, "-m", "dvc", "status", "evaluate")
    assert status.returncode == 0 and "up to date" in status.stdout, status.stdout[-3000:]
