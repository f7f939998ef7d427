"""Prefect flow: the demo profile over seeds, P3-GRPO and the paper's ablations, one DVC experiment each.

For every seed, one DVC experiment runs the whole default graph under ``infra/profiles/demo.yaml`` with
``common.seed`` set (world, data split, model init and training all follow it) and ``grpo.variant: p3``; then one
experiment per ablation (``grpo.variant: <name>``, evaluating ``grpo/<name>`` only): its world, data and SFT are
the p3 experiment's, restored from the DVC cache, so only GRPO and evaluate run again. Every experiment logs into
one MLflow experiment (``tracking.experiment``). After each, the run's evaluate outputs (aggregates and the
per-sample values of every reported metric) and its GRPO curve are copied under ``<out>/runs/seed<k>/<variant>/``;
``params.yaml`` is restored from git so no point inherits the previous one's overrides. At the end
``reports/reproduction/{summary.json,summary.md,*.png}`` are generated from those runs
(:mod:`autodrive_p3.evaluation.reproduction`), and the README's results block from them.

Run::

    python -m flows.reproduce --seeds 0 1 2            # the demo (README "Results"); about the 2-hour budget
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
from pathlib import Path

from prefect import flow, get_run_logger, task

REPO_ROOT = Path(__file__).resolve().parents[1]
ABLATIONS = ("planning_only", "no_kl", "group4", "no_history", "image_only")  # paper Tables 4 and 5
EXPERIMENT = "autodrive-p3-reproduction"
P3_MODELS = ("sft", "grpo/p3", "constant_velocity", "ego_mlp", "gt")


def experiment_args(profile: Path, seed: int, variant: str, experiment: str = EXPERIMENT) -> list[str]:
    """``dvc exp run`` arguments of one point: the profile's overrides, the seed, the variant and what to evaluate.

    >>> a = experiment_args(REPO_ROOT / "infra/profiles/demo.yaml", 1, "no_kl")
    >>> a[:3], a[-4:]
    (['exp', 'run', '-n'], ['-S', 'grpo.variant=no_kl', '-S', 'evaluate.models=[grpo/no_kl]'])

    """
    from autodrive_p3.config import read_yaml
    from autodrive_p3.profiles import load_profile, overrides

    sets = overrides(load_profile(profile, REPO_ROOT / "params.yaml"))
    models = P3_MODELS if variant == "p3" else (f"grpo/{variant}",)
    sets += [
        f"common.seed={seed}",
        f"tracking.experiment={experiment}",
        f"grpo.variant={variant}",
        "evaluate.models=[" + ",".join(models) + "]",
    ]
    declared = (read_yaml((REPO_ROOT / "params.yaml").read_text()).get("ablations") or {}).get("run") or []
    if variant in declared:
        # The root grpo stage trains the variant here, so ablations/dvc.yaml must not declare the same output
        # (DVC refuses overlapping outputs): its foreach list leaves the variant out for this point.
        sets.append("ablations.run=[" + ",".join(a for a in declared if a != variant) + "]")
    return ["exp", "run", "-n", f"repro-s{seed}-{variant}", *[x for s in sets for x in ("-S", s)]]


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


def _run(cmd: list[str], root: Path, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True, env=_env())
    if check and proc.returncode != 0:
        raise RuntimeError(
            f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
        )
    return proc


def _params(root: Path) -> dict:
    from autodrive_p3.config import read_yaml

    return read_yaml((root / "params.yaml").read_text())


@task(retries=1, retry_delay_seconds=10, task_run_name="repro-s{seed}-{variant}")
def run_point(profile: Path, seed: int, variant: str, out: Path, root: Path = REPO_ROOT) -> Path:
    """One DVC experiment, then its outputs copied to ``out/runs/seed<seed>/<variant>``; params.yaml restored."""
    from autodrive_p3.evaluation.reproduction import collect_run

    logger = get_run_logger()
    args = experiment_args(profile, seed, variant)
    _run([sys.executable, "-m", "dvc", "exp", "remove", args[3]], root, check=False)  # a rerun replaces its point
    logger.info("dvc %s", " ".join(args))
    try:
        _run([sys.executable, "-m", "dvc", *args], root)
        p = _params(root)  # the point's params, as DVC applied them
        reports, data = root / p["common"]["reports_dir"], root / p["common"]["data_dir"]
        dest = out / "runs" / f"seed{seed}" / variant
        shutil.rmtree(dest, ignore_errors=True)
        dest.mkdir(parents=True)
        shutil.copy(reports / "evaluate" / "metrics.json", dest / "evaluate.json")
        rows = collect_run(reports, data, p["evaluate"]["models"])
        (dest / "per_sample.json").write_text(json.dumps(rows))
        for name in ("curve.csv", "metrics.json"):
            if (reports / "grpo" / variant / name).is_file():
                shutil.copy(reports / "grpo" / variant / name, dest / f"grpo_{name}")
        if (reports / "sft" / "metrics.json").is_file():
            shutil.copy(reports / "sft" / "metrics.json", dest / "sft_metrics.json")
        (dest / "params.json").write_text(json.dumps(p, indent=1))
    finally:
        _run(["git", "checkout", "--", "params.yaml"], root)  # the next point starts from the committed params
    return dest


@flow(name="autodrive-p3-reproduce", log_prints=True)
def reproduce(
    seeds: list[int] = (0, 1, 2),
    variants: list[str] = ABLATIONS,
    profile: str = "infra/profiles/demo.yaml",
    out: str = "reports/reproduction",
    root: str | None = None,
    summarize_only: bool = False,
) -> dict:
    """Every seed's p3 point, then its ablation points; then the summary. Returns summary.json's content."""
    from autodrive_p3.evaluation.report_reproduction import readme_block, update_readme, write_report

    root_path = Path(root) if root else REPO_ROOT
    out_path = root_path / out
    if not summarize_only:
        dirty = _run(["git", "status", "--porcelain", "--", "params.yaml"], root_path).stdout.strip()
        if dirty:
            raise RuntimeError("params.yaml has uncommitted changes; commit or stash them first (they would leak)")
        for seed in seeds:
            for variant in ("p3", *variants):
                run_point(root_path / profile, seed, variant, out_path, root_path)
    command = "python -m flows.reproduce --seeds " + " ".join(str(x) for x in seeds)
    if list(variants) != list(ABLATIONS):
        command += " --variants " + " ".join(variants)
    if profile != "infra/profiles/demo.yaml":
        command += f" --profile {profile}"
    summary = write_report(out_path, seeds=list(seeds), command=command)
    if profile == "infra/profiles/demo.yaml":  # the README shows the demo's results, never a smoke run's
        update_readme(root_path / "README.md", readme_block(summary, command))
    return summary


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--variants", nargs="*", default=list(ABLATIONS))
    ap.add_argument("--profile", default="infra/profiles/demo.yaml")
    ap.add_argument("--out", default="reports/reproduction")
    ap.add_argument("--summarize-only", action="store_true")
    ap.add_argument("--dry-run", action="store_true")
    a = ap.parse_args(argv)
    if a.dry_run:
        for seed in a.seeds:
            for variant in ("p3", *a.variants):
                print("dvc", " ".join(experiment_args(REPO_ROOT / a.profile, seed, variant)))
        return
    reproduce(a.seeds, a.variants, a.profile, a.out, summarize_only=a.summarize_only)


if __name__ == "__main__":
    main()
