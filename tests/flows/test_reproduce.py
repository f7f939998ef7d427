"""flows.reproduce end to end on the smoke profile: DVC experiments per seed and variant, the report from the runs.

Slow tier (a few minutes: two DVC experiments of the whole graph at smoke size): ``pytest -m slow``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import yaml

from autodrive_p3.config import load_params
from flows.reproduce import ABLATIONS, _run, experiment_args
from tests.e2e.test_repro import fresh_repo

ROOT = Path(__file__).resolve().parents[2]


def test_each_point_sets_seed_variant_and_what_it_evaluates():
    p3 = experiment_args(ROOT / "infra/profiles/demo.yaml", 2, "p3")
    assert p3[3] == "repro-s2-p3"
    sets = [p3[i + 1] for i, x in enumerate(p3) if x == "-S"]
    assert "common.seed=2" in sets and "grpo.variant=p3" in sets and "build_data.val_fraction=0.1" in sets
    assert sets[-1] == "evaluate.models=[sft,grpo/p3,constant_velocity,ego_mlp,gt]"  # after the profile's own
    ablation = experiment_args(ROOT / "infra/profiles/demo.yaml", 0, "no_kl")
    assert ablation[-1] == "evaluate.models=[grpo/no_kl]"
    # ablations/dvc.yaml declares no stage by default (ablations.run: []): nothing to leave out
    assert not [x for x in ablation if x.startswith(("ablations.run=", "grpo.ablations="))]
    # the paper's Tables 4 and 5, each a variant that params.yaml defines
    assert ABLATIONS == ("planning_only", "no_kl", "group4", "no_history", "image_only")
    assert set(ABLATIONS) <= set(load_params(ROOT / "params.yaml").grpo.variants)


def test_an_ablation_point_leaves_its_variant_out_of_the_declared_ablations(tmp_path, monkeypatch):
    """The root grpo stage trains no_kl: ablations/dvc.yaml's foreach must not declare models/grpo/no_kl too."""
    import flows.reproduce

    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["ablations"]["run"] = ["no_kl", "group4"]
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    monkeypatch.setattr(flows.reproduce, "REPO_ROOT", tmp_path)
    ablation = experiment_args(ROOT / "infra/profiles/demo.yaml", 0, "no_kl")
    assert ablation[-1] == "ablations.run=[group4]"


def test_the_stages_run_on_this_interpreter_and_thread_cap_without_make(tmp_path, monkeypatch):
    # dvc runs `python -m stages.<name>`: with only the system's bin on PATH it would import no autodrive_p3.
    monkeypatch.setenv("PATH", "/usr/bin:/bin")
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    code = "import os, sys; print(sys.executable, os.environ['OMP_NUM_THREADS'])"
    exe, threads = _run(["python", "-c", code], tmp_path).stdout.split()
    assert Path(exe).parent == Path(sys.executable).parent
    assert threads == "1"  # the Makefile's thread cap, also without make
    monkeypatch.setenv("OMP_NUM_THREADS", "4")  # ... where the caller has not set one
    assert _run(["python", "-c", code], tmp_path).stdout.split()[1] == "4"


@pytest.mark.slow
def test_reproduce_smoke_writes_the_report_from_real_experiments(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    run = fresh_repo(repo)
    params_before = (repo / "params.yaml").read_text()
    flow = run(
        sys.executable, "-m", "flows.reproduce", "--seeds", "0", "--variants", "planning_only",
        "--profile", "infra/profiles/smoke.yaml",
    )  # fmt: skip
    assert flow.returncode == 0, flow.stdout[-3000:] + flow.stderr[-3000:]
    out = repo / "reports" / "reproduction"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == [0]
    for policy in ("sft", "grpo/p3", "grpo/planning_only", "constant_velocity"):
        assert len(summary["policies"][policy]["nuscenes"]["stp3/l2_avg"]["per_seed"]) == 1
    assert "pdms_v1" in summary["paired"]["p3-planning_only"]["navsim"]
    assert (out / "summary.md").read_text().count("| grpo/p3 |") == 2
    assert (out / "kl.png").is_file() and (out / "reward.png").is_file()
    # the held-out reward was measured during training, on the validation split
    curve = (out / "runs" / "seed0" / "p3" / "grpo_curve.csv").read_text()
    assert "heldout/reward" in curve.splitlines()[0]
    point = json.loads((out / "runs" / "seed0" / "planning_only" / "params.json").read_text())
    assert point["grpo"]["variant"] == "planning_only" and point["grpo"]["eval_split"] == "val"
    assert (repo / "params.yaml").read_text() == params_before  # no point leaks into the next or the workspace
    exps = run(sys.executable, "-m", "dvc", "exp", "list", "--name-only", "--all-commits").stdout
    assert {"repro-s0-p3", "repro-s0-planning_only"} <= set(exps.split())
