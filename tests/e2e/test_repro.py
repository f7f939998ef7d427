"""The whole pipeline: `dvc repro` on the embedded default, in a fresh copy of the repository.

This is the README's `make repro` minus the install: every stage of dvc.yaml runs for real (world -> build_data ->
cot -> dataset_report, base_model -> sft -> grpo -> distill@fast -> evaluate -> register -> report), on the shipped
params.yaml, with a throwaway MLflow store. A second `dvc repro` must then have nothing to do.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# The first test also runs the module's `dvc repro` (every stage; measured 533-879 s at a load average of ~5 on 2
# cores): past pytest's 600 s default on a loaded machine, so a hang guard of its own
pytestmark = pytest.mark.timeout(1800)


def _copy_checkout(dst: Path) -> None:
    """Tracked and untracked-but-not-ignored files, as a clean clone (plus local edits) would have them."""
    files = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT, capture_output=True, check=True,
    ).stdout.decode().split("\0")  # fmt: skip
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file():
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / rel)


def fresh_repo(repo: Path):
    """``repo`` as a fresh clone of this checkout without its dvc.lock, committed; returns ``run(*cmd)`` there.

    The committed dvc.lock records the reference run (reports/README.md); without it every stage must run.
    """
    _copy_checkout(repo)
    for lock in (repo / "dvc.lock", repo / "ablations" / "dvc.lock"):
        lock.unlink(missing_ok=True)
    env = {
        **os.environ,
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
        "PYTHONPATH": f"{repo / 'src'}{os.pathsep}{repo}",
        "MLFLOW_TRACKING_URI": f"sqlite:///{repo}/mlruns/mlflow.db",
        "OMP_NUM_THREADS": "1",
    }

    def run(*cmd):
        return subprocess.run(cmd, cwd=repo, env=env, capture_output=True, text=True)

    for cmd in (
        ["git", "init", "-q"],
        ["git", "add", "-A"],
        ["git", "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "snapshot"],
    ):
        assert run(*cmd).returncode == 0
    return run


@pytest.fixture(scope="module")
def repro(tmp_path_factory):
    repo = tmp_path_factory.mktemp("repo")
    run = fresh_repo(repo)
    first = run(sys.executable, "-m", "dvc", "repro")
    return repo, run, first


@pytest.mark.e2e
def test_dvc_repro_runs_every_stage(repro):
    repo, _, first = repro
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    stages = [line.split("'")[1] for line in first.stdout.splitlines() if line.startswith("Running stage")]
    assert {"world", "build_data", "cot", "dataset_report", "base_model", "sft", "evaluate", "grpo"} <= set(stages)
    # rejection-sampling distillation: the fast student is trained and scored; detailed is left out of distill.modes
    assert {"distill@fast", "distill@detailed", "adaptive"} <= set(stages)
    distilled = json.loads((repo / "reports/distill/fast/metrics.json").read_text())
    assert 0 < distilled["kept_fraction"] <= 1 and distilled["reward_mean_kept"] >= distilled["reward_mean_all"]
    assert json.loads((repo / "reports/distill/detailed/metrics.json").read_text()) == {"skipped": 1.0}
    metrics = json.loads((repo / "reports/evaluate/metrics.json").read_text())
    assert {"sft", "constant_velocity", "gt"} <= set(metrics)
    assert {"nuscenes", "navsim"} <= set(metrics["gt"])
    # the GT trajectory is the sanity upper bound of the open-loop metric
    assert metrics["gt"]["nuscenes"]["stp3/l2_avg"] < 0.01
    assert (repo / "reports/dataset_report/dataset_report.md").exists()
    # the per-model answers are a DVC output of evaluate, left in place by the repro (P3-17)
    assert (repo / "reports/evaluate/predictions/sft/nuscenes.parquet").is_file()
    # one mode per chain: the fast chain is scored once per model, in fast mode, and so is the untrained base
    assert not [k for k in metrics if "@" in k]
    runtime = (repo / "reports/evaluate/runtime.md").read_text()
    assert "| sft | fast |" in runtime and "| grpo/p3 | fast |" in runtime and "| base | fast |" in runtime
    assert "| distill/fast | fast |" in runtime
    # the adaptive stage runs and is off in the default (adaptive.train: false): a skip record, nothing evaluated
    assert json.loads((repo / "reports/adaptive/metrics.json").read_text()) == {"skipped": 1.0}
    assert "adaptive" not in metrics and (repo / "models/adaptive/skipped.json").is_file()
    assert {"register", "report"} <= set(stages)


@pytest.mark.e2e
def test_first_repro_registers_and_promotes(repro):
    """Each evaluated model folder is a version per benchmark. The first run has no champion: the first candidate
    (evaluate.models order) within register.max_unparsable_rate is promoted (the baseline gates are advisory by
    default), one above it stays a challenger. Which one that is depends on how the tiny model trained (SFT parses
    about half of the NAVSIM answers, near the 0.5 limit), so the rule is checked, not a model."""
    repo, run, first = repro
    assert first.returncode == 0
    decision = json.loads((repo / "reports/register/decision.json").read_text())
    assert set(decision["registered_models"]) == {"autodrive-p3-nuscenes-fast", "autodrive-p3-navsim-fast"}
    promoted_any = False
    for name, entry in decision["registered_models"].items():
        outcomes = [(c["model"], c["outcome"], c["decision"]) for c in entry["candidates"]]
        assert [m for m, _, _ in outcomes] == ["sft", "grpo/p3", "distill/fast"], name
        parsed = [d["unparsable_rate"]["passed"] for _, _, d in outcomes]
        assert all(not g["blocking"] for _, _, d in outcomes for k, g in d["gates"].items() if k != "champion")
        if any(parsed):
            first_ok = parsed.index(True)
            assert [o for _, o, _ in outcomes[: first_ok + 1]] == ["challenger"] * first_ok + ["promoted"], entry
            assert outcomes[first_ok][2]["champion_before"] is None
            assert entry["aliases"]["champion"] == str(first_ok + 1)  # versions 1, 2, 3 in candidate order
            promoted_any = True
        else:
            assert "champion" not in entry["aliases"], entry
    assert promoted_any  # SFT parses ~97 % of the nuScenes answers: a first champion exists
    paper = (repo / "reports/paper/README.md").read_text()
    assert "## Table 1" in paper and "## Table 5" in paper and "not run" in paper  # ablations are on demand
    assert {"kl.png", "reward_total.png"} <= {p.name for p in (repo / "reports/paper/figures").iterdir()}
    listed = run(sys.executable, "-m", "autodrive_p3.cli", "registry", "list")
    assert listed.returncode == 0, listed.stderr[-2000:]
    assert "autodrive-p3-nuscenes-fast  aliases: " in listed.stdout and re.search(r"@champion=\d", listed.stdout)


@pytest.mark.e2e
def test_second_repro_is_a_no_op(repro):
    _, run, first = repro
    assert first.returncode == 0
    second = run(sys.executable, "-m", "dvc", "repro")
    assert second.returncode == 0, second.stderr[-3000:]
    assert "Running stage" not in second.stdout, second.stdout[-3000:]
    # clean (timings live in untracked timings.json files, never in hashed metric files); a bare `dvc status`
    # also reads ablations/dvc.yaml, whose on-demand stages are declared only when `ablations.run` lists them
    status = run(sys.executable, "-m", "dvc", "status")
    assert status.returncode == 0 and "up to date" in status.stdout, status.stdout[-3000:]


@pytest.mark.e2e
def test_dvc_metrics_show_is_readable(repro):
    """Headline metrics per stage (evaluate's every sub-metric is reports/evaluate/all_metrics.json)."""
    _, run, first = repro
    assert first.returncode == 0
    shown = run(sys.executable, "-m", "dvc", "metrics", "show", "--json")
    assert shown.returncode == 0, shown.stderr[-2000:]

    def leaves(d) -> int:
        return sum(leaves(v) for v in d.values()) if isinstance(d, dict) else 1

    files = json.loads(shown.stdout)[""]["data"]  # DVC 3.67: revision "" is the workspace
    # the root pipeline's files (git also holds an earlier run's on-demand ablation metrics, ablations/dvc.yaml)
    files = {k: v for k, v in files.items() if not k.startswith("reports/grpo/") or k.startswith("reports/grpo/p3/")}
    assert "reports/register/metrics.json" in files and "reports/paper/metrics.json" in files
    # evaluate's headline: at most 12 reported metrics per policy (its 65 sub-metrics each are in all_metrics.json)
    evaluate = files["reports/evaluate/metrics.json"]["data"]
    assert all(leaves(per) <= 12 for per in evaluate.values()), evaluate
    assert leaves(files) < 300, leaves(files)  # measured 202 (it was about 775 with evaluate's full file)
    assert not any("seconds" in json.dumps(v) for v in files.values())


@pytest.mark.e2e
def test_the_committed_sweep_point_reruns_from_grpo(repro):
    """flows.sweep forces its committed point (DVC finds it cached and would run nothing): `--single-item --force`
    with GRPO and every stage after it as targets reruns those, never the world, data or SFT (P3-11 item 6). Dry
    run of the flags the sweep gives `dvc exp run`, on the finished repro."""
    from flows.sweep import committed_point, sweep_points

    _, run, first = repro
    assert first.returncode == 0
    point = next(p for p in sweep_points(committed=committed_point(ROOT)) if "--force" in p)
    flags = point[point.index("--single-item") :]
    dry = run(sys.executable, "-m", "dvc", "repro", "--dry", *flags)
    assert dry.returncode == 0, dry.stderr[-2000:]
    stages = {line.split("'")[1] for line in dry.stdout.splitlines() if line.startswith("Running stage")}
    assert {"grpo", "evaluate", "register", "report"} <= stages, dry.stdout[-2000:]
    assert not stages & {"world", "build_data", "cot", "base_model", "sft"}, stages
