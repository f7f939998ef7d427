"""Prefect flow: the demo profile over seeds, P3-GRPO and the paper's ablations, one DVC experiment each.

For every seed, one DVC experiment runs the whole default graph under ``infra/profiles/demo.yaml`` with
``common.seed`` set (world, data split, model init and training all follow it) and ``grpo.variant: p3``; then one
experiment per ablation (``grpo.variant: <name>``, evaluating ``grpo/<name>`` only, the graph run up to evaluate):
its world, data and SFT are the p3 experiment's, restored from the DVC cache, so only GRPO and evaluate run again.
Every experiment logs into one MLflow experiment (``tracking.experiment``). After each, the run's evaluate outputs
(aggregates and the per-sample values of every reported metric) and its GRPO curve are copied under
``<out>/runs/seed<k>/<variant>/``;
``params.yaml`` is restored from git so no point inherits the previous one's overrides. At the end
``reports/reproduction/{summary.json,summary.md,*.png}`` are generated from those runs
(:mod:`autodrive_p3.evaluation.reproduction`), and the README's results block from them.

``--lanes N`` runs N seeds at once (one per core: each point is one CPU-bound process), in N workspaces: the repo
root and N-1 local clones of its HEAD under ``.dvc/tmp/repro-lanes/`` that share its DVC cache and its MLflow
store. A seed's points stay in one lane, one after the other: an ablation point finds its world, data and SFT
through that workspace's ``dvc.lock`` (DVC's run cache cannot restore them: every stage has a ``persist`` output,
which DVC never run-caches), so a free lane takes the next seed, not the next point. A lane's finished experiment
is fetched into the root's git, so ``dvc exp list`` there shows every point. The clones run the committed code, so
with more than one lane the flow refuses uncommitted changes outside the files the points write themselves
(``dvc.lock`` files, ``reports/``).

Run::

    python -m flows.reproduce --seeds 0 1 2            # the demo (README "Results"); about the 2-hour budget
    python -m flows.reproduce --seeds 0 1 2 --lanes 2  # two seeds at once (2 cores)
    python -m flows.reproduce --seeds 0 --profile infra/profiles/smoke.yaml --variants planning_only
    python -m flows.reproduce --summarize-only         # regenerate the report from <out>/runs
    python -m flows.reproduce --dry-run                # print the dvc commands

It refuses to start when params.yaml has uncommitted changes (they would leak into every experiment).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from prefect import flow, get_run_logger, task
from prefect.task_runners import ThreadPoolTaskRunner

REPO_ROOT = Path(__file__).resolve().parents[1]
ABLATIONS = ("planning_only", "no_kl", "group4", "no_history", "image_only")  # paper Tables 4 and 5
EXPERIMENT = "autodrive-p3-reproduction"
P3_MODELS = ("sft", "grpo/p3", "constant_velocity", "ego_mlp", "gt")
# An ablation point's dvc target: its GRPO and evaluate (and what they need). The stages after evaluate (closed_loop,
# register, report) feed nothing the summary reads; closed_loop alone took 46-60 s of each ablation point.
ABLATION_TARGET = "evaluate"
LANES_DIR = Path(".dvc/tmp/repro-lanes")  # the extra workspaces of --lanes (git ignores .dvc/tmp)
# What a point writes into tracked files itself (dvc.lock files, metrics and curves under reports/): uncommitted
# changes there do not make the lanes' clones of HEAD differ from the root.
POINT_WRITES = ("dvc.lock", "reports/")


def experiment_args(profile: Path, seed: int, variant: str, experiment: str = EXPERIMENT) -> list[str]:
    """``dvc exp run`` arguments of one point: the profile's overrides, the seed, the variant and what to evaluate.

    An ablation point runs the graph up to ``evaluate`` only (:data:`ABLATION_TARGET`).

    >>> a = experiment_args(REPO_ROOT / "infra/profiles/demo.yaml", 1, "no_kl")
    >>> a[:3], a[-5:]
    (['exp', 'run', '-n'], ['-S', 'grpo.variant=no_kl', '-S', 'evaluate.models=[grpo/no_kl]', 'evaluate'])

    """
    from autodrive_p3.config import read_yaml
    from autodrive_p3.profiles import load_profile, merge, overrides

    profile_values = load_profile(profile, REPO_ROOT / "params.yaml")
    sets = overrides(profile_values)
    params = merge(read_yaml((REPO_ROOT / "params.yaml").read_text()), profile_values)
    models = P3_MODELS if variant == "p3" else (f"grpo/{variant}",)
    sets += [
        f"common.seed={seed}",
        f"tracking.experiment={experiment}",
        f"grpo.variant={variant}",
        "evaluate.models=[" + ",".join(models) + "]",
    ]
    declared = (params.get("ablations") or {}).get("run") or []
    if variant in declared:
        # The root grpo stage trains the variant here, so ablations/dvc.yaml must not declare the same output
        # (DVC refuses overlapping outputs): its foreach list leaves the variant out for this point.
        sets.append("ablations.run=[" + ",".join(a for a in declared if a != variant) + "]")
    target = [] if variant == "p3" else [ABLATION_TARGET]
    return ["exp", "run", "-n", f"repro-s{seed}-{variant}", *[x for s in sets for x in ("-S", s)], *target]


# What the Makefile exports, for a flow started without make: thread caps (on 2 cores torch's OpenMP threads spin
# against any other process and a step slows down 10x: seen as a text warm-up at 4 s per step instead of 0.5 s)
# and the offline switches. Set only where the caller has not.
RUN_ENV = {
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "TOKENIZERS_PARALLELISM": "false",
    "HF_HUB_OFFLINE": "1",
    "TRANSFORMERS_OFFLINE": "1",
    "HF_DATASETS_OFFLINE": "1",
    "DVC_NO_ANALYTICS": "1",
    "MLFLOW_ENABLE_TELEMETRY": "false",
    "DO_NOT_TRACK": "1",
}


def _env() -> dict[str, str]:
    """The environment of the dvc commands: :data:`RUN_ENV` where unset, and this interpreter's bin first on PATH,
    so the stages' ``python`` is this one (``.venv/bin/python -m flows.reproduce`` without an activated venv would
    otherwise run them on the system's)."""
    path = os.environ.get("PATH")
    return {**RUN_ENV, **os.environ, "PATH": str(Path(sys.executable).parent) + (os.pathsep + path if path else "")}


def _run(
    cmd: list[str], root: Path, check: bool = True, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True, env={**_env(), **(env or {})})
    if check and proc.returncode != 0:
        raise RuntimeError(
            f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
        )
    return proc


def _params(root: Path) -> dict:
    from autodrive_p3.config import read_yaml

    return read_yaml((root / "params.yaml").read_text())


def uncommitted_inputs(root: Path) -> list[str]:
    """Tracked paths with uncommitted changes that a clone of HEAD would not have, outside :data:`POINT_WRITES`."""
    out = _run(["git", "status", "--porcelain", "--untracked-files=no"], root).stdout
    paths = [line[3:].split(" -> ")[-1].strip('"') for line in out.splitlines() if line.strip()]
    return [p for p in paths if not (p.endswith(POINT_WRITES[0]) or p.startswith(POINT_WRITES[1]))]


def prepare_lanes(root: Path, n: int) -> list[Path]:
    """The workspaces of ``n`` seeds at once: ``root``, then ``n - 1`` clones of its HEAD sharing its DVC cache.

    A clone is made once under :data:`LANES_DIR` and moved to the root's HEAD on every call; its untracked files
    (DVC outputs, uncached checkpoints, which the stages' resume checks against their params) stay.
    """
    if n < 1:
        raise ValueError(f"--lanes must be at least 1, got {n}")
    if n == 1:
        return [root]
    dirty = uncommitted_inputs(root)
    if dirty:
        raise RuntimeError(
            "--lanes > 1 runs the other lanes on a clone of HEAD, which would not have these uncommitted changes "
            "(commit or stash them first): " + ", ".join(dirty)
        )
    head = _run(["git", "rev-parse", "HEAD"], root).stdout.strip()
    cache = _run([sys.executable, "-m", "dvc", "cache", "dir"], root).stdout.strip()
    lanes = [root]
    for k in range(1, n):
        lane = root / LANES_DIR / f"lane{k}"
        if not (lane / ".git").is_dir():
            shutil.rmtree(lane, ignore_errors=True)
            lane.parent.mkdir(parents=True, exist_ok=True)
            _run(["git", "clone", "--quiet", "--no-checkout", str(root), str(lane)], root)
        _run(["git", "fetch", "--quiet", str(root), head], lane)
        _run(["git", "checkout", "--quiet", "--force", "--detach", head], lane)
        _run([sys.executable, "-m", "dvc", "config", "--local", "cache.dir", cache], lane)
        lanes.append(lane)
    return lanes


_BUSY: set[Path] = set()
_LANE_FREED = threading.Condition()


@contextmanager
def _free_lane(lanes: Sequence[Path]) -> Iterator[Path]:
    """The first lane no other point holds (waiting for one), held until the block ends."""
    with _LANE_FREED:
        _LANE_FREED.wait_for(lambda: any(x not in _BUSY for x in lanes))
        lane = next(x for x in lanes if x not in _BUSY)
        _BUSY.add(lane)
    try:
        yield lane
    finally:
        with _LANE_FREED:
            _BUSY.discard(lane)
            _LANE_FREED.notify_all()


def _fetch_experiment(lane: Path, root: Path, name: str) -> None:
    """The experiment ``name`` of a lane's clone, as a ref of the root's git (``dvc exp list`` there shows it)."""
    refs = _run(["git", "for-each-ref", "--format=%(refname)", "refs/exps"], lane).stdout.split()
    for ref in refs:
        if ref.endswith("/" + name) and not ref.startswith("refs/exps/exec/"):
            _run(["git", "fetch", "--quiet", str(lane), f"+{ref}:{ref}"], root)


@task(retries=1, retry_delay_seconds=10, task_run_name="repro-s{seed}-{variant}")
def run_point(
    profile: Path, seed: int, variant: str, out: Path, root: Path = REPO_ROOT, lane: Path | None = None
) -> Path:
    """One DVC experiment in ``lane`` (default: ``root``), then its outputs copied to
    ``out/runs/seed<seed>/<variant>``; the lane's params.yaml restored."""
    from autodrive_p3.config import load_params
    from autodrive_p3.evaluation.reproduction import collect_run
    from flows.sweep import point_env

    logger = get_run_logger()
    args = experiment_args(profile, seed, variant)
    lane = lane or root
    # every lane logs into the root's MLflow store (a relative sqlite URI would mean one store per lane)
    env = {"MLFLOW_TRACKING_URI": point_env(root)["MLFLOW_TRACKING_URI"]}
    _run([sys.executable, "-m", "dvc", "exp", "remove", args[3]], lane, check=False)  # a rerun replaces it
    logger.info("dvc %s (in %s)", " ".join(args), lane)
    try:
        _run([sys.executable, "-m", "dvc", *args], lane, env=env)
        p = _params(lane)  # the point's params, as DVC applied them
        reports, data = lane / p["common"]["reports_dir"], lane / p["common"]["data_dir"]
        dest = out / "runs" / f"seed{seed}" / variant
        shutil.rmtree(dest, ignore_errors=True)
        dest.mkdir(parents=True)
        shutil.copy(reports / "evaluate" / "metrics.json", dest / "evaluate.json")
        rows = collect_run(reports, data, load_params(lane / "params.yaml").evaluate.models)  # names resolved
        (dest / "per_sample.json").write_text(json.dumps(rows))
        for name in ("curve.csv", "metrics.json"):
            if (reports / "grpo" / variant / name).is_file():
                shutil.copy(reports / "grpo" / variant / name, dest / f"grpo_{name}")
        if (reports / "sft" / "metrics.json").is_file():
            shutil.copy(reports / "sft" / "metrics.json", dest / "sft_metrics.json")
        (dest / "params.json").write_text(json.dumps(p, indent=1))
        if lane != root:
            _fetch_experiment(lane, root, args[3])
    finally:
        _run(["git", "checkout", "--", "params.yaml"], lane)  # its next point starts from the committed params
    return dest


@task(task_run_name="repro-s{seed}")
def run_seed(
    profile: Path, seed: int, variants: Sequence[str], out: Path, root: Path, lanes: Sequence[Path]
) -> list[Path]:
    """A seed's p3 point, then its ablation points, in the first free lane."""
    with _free_lane(lanes) as lane:
        return [run_point(profile, seed, v, out, root, lane) for v in ("p3", *variants)]


@flow(name="autodrive-p3-reproduce", log_prints=True)
def reproduce(
    seeds: list[int] = (0, 1, 2),
    variants: list[str] = ABLATIONS,
    profile: str = "infra/profiles/demo.yaml",
    out: str = "reports/reproduction",
    root: str | None = None,
    summarize_only: bool = False,
    lanes: int = 1,
) -> dict:
    """Every seed's p3 point, then its ablation points, ``lanes`` seeds at once; then the summary. Returns
    summary.json's content. :func:`reproduce_in_lanes` gives the task runner one worker per lane, so the seeds start
    in the order given."""
    from autodrive_p3.evaluation.report_reproduction import readme_block, update_readme, write_report

    root_path = Path(root) if root else REPO_ROOT
    out_path = root_path / out
    if not summarize_only:
        dirty = _run(["git", "status", "--porcelain", "--", "params.yaml"], root_path).stdout.strip()
        if dirty:
            raise RuntimeError("params.yaml has uncommitted changes; commit or stash them first (they would leak)")
        workspaces = prepare_lanes(root_path, lanes)
        futures = [
            run_seed.submit(root_path / profile, s, list(variants), out_path, root_path, workspaces) for s in seeds
        ]
        for future in futures:
            future.wait()  # every point ends (or fails) before the flow does
        for future in futures:
            future.result()  # raises the first failed point's error
    command = "python -m flows.reproduce --seeds " + " ".join(str(x) for x in seeds)
    if list(variants) != list(ABLATIONS):
        command += " --variants " + " ".join(variants)
    if profile != "infra/profiles/demo.yaml":
        command += f" --profile {profile}"
    summary = write_report(out_path, seeds=list(seeds), command=command)
    if profile == "infra/profiles/demo.yaml":  # the README shows the demo's results, never a smoke run's
        update_readme(root_path / "README.md", readme_block(summary, command))
    return summary


def reproduce_in_lanes(lanes: int = 1, **kwargs) -> dict:
    """:func:`reproduce` with one task-runner worker per lane (``lanes`` seeds at once)."""
    return reproduce.with_options(task_runner=ThreadPoolTaskRunner(max_workers=lanes))(lanes=lanes, **kwargs)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--variants", nargs="*", default=list(ABLATIONS))
    ap.add_argument("--profile", default="infra/profiles/demo.yaml")
    ap.add_argument("--out", default="reports/reproduction")
    ap.add_argument("--summarize-only", action="store_true")
    ap.add_argument("--dry-run", action="store_true")
    ap.add_argument("--lanes", type=int, default=1, help="points run at once, one per core (workspaces: see above)")
    a = ap.parse_args(argv)
    if a.dry_run:
        for seed in a.seeds:
            for variant in ("p3", *a.variants):
                print("dvc", " ".join(experiment_args(REPO_ROOT / a.profile, seed, variant)))
        return
    reproduce_in_lanes(
        a.lanes, seeds=a.seeds, variants=a.variants, profile=a.profile, out=a.out, summarize_only=a.summarize_only
    )


if __name__ == "__main__":
    main()
