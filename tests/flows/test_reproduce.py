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
from flows.reproduce import (
    ABLATIONS,
    LANES_DIR,
    _fetch_experiment,
    _free_lane,
    _run,
    experiment_args,
    prepare_lanes,
    uncommitted_inputs,
)
from tests.e2e.test_repro import fresh_repo

ROOT = Path(__file__).resolve().parents[2]


def test_each_point_sets_seed_variant_and_what_it_evaluates():
    p3 = experiment_args(ROOT / "infra/profiles/demo.yaml", 2, "p3")
    assert p3[3] == "repro-s2-p3"
    sets = [p3[i + 1] for i, x in enumerate(p3) if x == "-S"]
    assert "common.seed=2" in sets and "grpo.variant=p3" in sets and "build_data.val_fraction=0.1" in sets
    assert sets[-1] == "evaluate.models=[sft,grpo/p3,constant_velocity,ego_mlp,gt]"  # after the profile's own
    assert p3[-1] == sets[-1]  # the whole graph: no target
    ablation = experiment_args(ROOT / "infra/profiles/demo.yaml", 0, "no_kl")
    assert ablation[-2:] == ["evaluate.models=[grpo/no_kl]", "evaluate"]  # up to evaluate: no closed loop, registry
    # closed_loop.policies names `grpo` (grpo/<grpo.variant>): the variant alone moves what the closed loop drives
    assert not [x for x in p3 + ablation if x.startswith("closed_loop.")]
    # ablations/dvc.yaml declares no stage by default (ablations.run: []): nothing to leave out
    assert not [x for x in ablation if x.startswith(("ablations.run=", "grpo.ablations="))]
    # the paper's Tables 4 and 5, each a variant that params.yaml defines
    assert ABLATIONS == ("planning_only", "no_kl", "group4", "no_history", "image_only")
    assert set(ABLATIONS) <= set(load_params(ROOT / "params.yaml").grpo.variants)


@pytest.mark.parametrize("variant", ("p3", *ABLATIONS))
def test_every_points_params_load(tmp_path, variant):
    """What `dvc exp run -S ...` writes for a point must pass the stages' own params checks (a planning_only point
    once failed every stage: grpo.variant was refused while the paper's list grpo.ablations named it)."""
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    args = experiment_args(ROOT / "infra/profiles/demo.yaml", 0, variant)
    for key, _, value in (args[i + 1].partition("=") for i, x in enumerate(args) if x == "-S"):
        *path, last = key.split(".")
        node = params
        for part in path:
            node = node.setdefault(part, {})
        node[last] = yaml.safe_load(value)
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    loaded = load_params(tmp_path / "params.yaml")
    assert loaded.grpo.variant == variant and loaded.common.seed == 0
    assert f"grpo/{variant}" in loaded.closed_loop.policies  # what the point's closed_loop stage drives


def test_an_ablation_point_leaves_its_variant_out_of_the_declared_ablations(tmp_path, monkeypatch):
    """The root grpo stage trains no_kl: ablations/dvc.yaml's foreach must not declare models/grpo/no_kl too."""
    import flows.reproduce

    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["ablations"]["run"] = ["no_kl", "group4"]
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    monkeypatch.setattr(flows.reproduce, "REPO_ROOT", tmp_path)
    ablation = experiment_args(ROOT / "infra/profiles/demo.yaml", 0, "no_kl")
    assert ablation[-2:] == ["ablations.run=[group4]", "evaluate"]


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


def _git_dvc_repo(path: Path) -> Path:
    """A committed git + DVC repo with the kinds of tracked files a point writes and one it must not."""
    path.mkdir()
    for name, text in {"src/a.py": "x = 1\n", "dvc.lock": "a\n", "reports/sft/metrics.json": "{}\n"}.items():
        (path / name).parent.mkdir(parents=True, exist_ok=True)
        (path / name).write_text(text)
    for cmd in (
        ["git", "init", "-q"],
        [sys.executable, "-m", "dvc", "init", "-q"],
        ["git", "add", "-A"],
        ["git", "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "one"],
    ):
        _run(cmd, path)
    return path


def test_lanes_are_clones_of_head_sharing_the_dvc_cache(tmp_path):
    root = _git_dvc_repo(tmp_path / "root")
    assert prepare_lanes(root, 1) == [root]  # one lane: the workspace itself, nothing made
    assert not (root / LANES_DIR).exists()
    lanes = prepare_lanes(root, 3)
    assert lanes == [root, root / LANES_DIR / "lane1", root / LANES_DIR / "lane2"]
    head = _run(["git", "rev-parse", "HEAD"], root).stdout
    cache = _run([sys.executable, "-m", "dvc", "cache", "dir"], root).stdout
    for lane in lanes[1:]:
        assert _run(["git", "rev-parse", "HEAD"], lane).stdout == head
        assert _run([sys.executable, "-m", "dvc", "cache", "dir"], lane).stdout == cache
    assert _run(["git", "status", "--porcelain"], root).stdout == ""  # the clones are invisible to the root's git
    # a new commit: the existing lanes move to it (made once, reused)
    (root / "src/a.py").write_text("x = 2\n")
    _run(["git", "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qam", "two"], root)
    assert prepare_lanes(root, 2)[1] == lanes[1]
    assert (lanes[1] / "src/a.py").read_text() == "x = 2\n"
    with pytest.raises(ValueError, match="at least 1"):
        prepare_lanes(root, 0)


def test_lanes_refuse_uncommitted_code_but_not_what_points_write(tmp_path):
    root = _git_dvc_repo(tmp_path / "root")
    (root / "dvc.lock").write_text("b\n")
    (root / "reports/sft/metrics.json").write_text('{"loss": 1}\n')
    assert uncommitted_inputs(root) == []  # a previous point's lock and metrics: the clones need neither
    assert len(prepare_lanes(root, 2)) == 2
    (root / "src/a.py").write_text("x = 3\n")
    assert uncommitted_inputs(root) == ["src/a.py"]
    with pytest.raises(RuntimeError, match="src/a.py"):  # a clone of HEAD would run other code than the root
        prepare_lanes(root, 2)


def test_each_lane_is_held_by_one_seed_at_a_time():
    import threading
    import time

    lanes = [Path("/lane0"), Path("/lane1")]
    held, lock, most = [], threading.Lock(), []

    def seed():
        with _free_lane(lanes) as lane:
            with lock:
                assert lane not in held  # never two seeds in one workspace
                held.append(lane)
                most.append(len(held))
            time.sleep(0.05)
            with lock:
                held.remove(lane)

    threads = [threading.Thread(target=seed) for _ in range(5)]  # more seeds than lanes: the rest wait
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=10)
    assert len(most) == 5 and max(most) == 2


def test_a_lanes_experiment_is_fetched_into_the_root(tmp_path):
    root = _git_dvc_repo(tmp_path / "root")
    lane = prepare_lanes(root, 2)[1]
    sha = _run(["git", "rev-parse", "HEAD"], lane).stdout.strip()
    ref = f"refs/exps/{sha[:2]}/{sha[2:]}/repro-s1-p3"
    _run(["git", "update-ref", ref, sha], lane)
    _run(["git", "update-ref", "refs/exps/exec/EXEC_BRANCH", sha], lane)  # DVC's in-run refs stay in the lane
    _fetch_experiment(lane, root, "repro-s1-p3")
    refs = _run(["git", "for-each-ref", "--format=%(refname)", "refs/exps"], root).stdout.split()
    assert refs == [ref]


@pytest.mark.slow
@pytest.mark.timeout(1800)  # two whole smoke graphs one after the other (600 s ran out on a loaded machine)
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


@pytest.mark.slow
@pytest.mark.timeout(1800)  # two whole smoke graphs at once (the first run, on a loaded machine, passed 600 s)
def test_reproduce_in_two_lanes_runs_two_seeds_at_once_into_one_store(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    run = fresh_repo(repo)
    flow = run(
        sys.executable, "-m", "flows.reproduce", "--seeds", "0", "1", "--variants", "--lanes", "2",
        "--profile", "infra/profiles/smoke.yaml", "--out", "reports/lanes",  # not the committed demo runs
    )  # fmt: skip
    assert flow.returncode == 0, flow.stdout[-3000:] + flow.stderr[-3000:]
    summary = json.loads((repo / "reports" / "lanes" / "summary.json").read_text())
    assert summary["seeds"] == [0, 1]
    per_seed = summary["policies"]["grpo/p3"]["nuscenes"]["stp3/l2_avg"]["per_seed"]
    assert len(per_seed) == 2
    seeds = {json.loads((repo / f"reports/lanes/runs/seed{s}/p3/params.json").read_text())["common"]["seed"]
             for s in (0, 1)}  # fmt: skip
    assert seeds == {0, 1}
    assert (repo / LANES_DIR / "lane1" / ".git").is_dir()
    # both experiments are the root's (the lane's fetched), and both logged into the root's MLflow store
    exps = run(sys.executable, "-m", "dvc", "exp", "list", "--name-only", "--all-commits").stdout.split()
    assert {"repro-s0-p3", "repro-s1-p3"} <= set(exps)
    import mlflow

    client = mlflow.MlflowClient(f"sqlite:///{repo}/mlruns/mlflow.db")
    runs = client.search_runs([client.get_experiment_by_name("autodrive-p3-reproduction").experiment_id])
    assert {r.data.params.get("common.seed") for r in runs} >= {"0", "1"}
