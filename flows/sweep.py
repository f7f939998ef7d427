"""Prefect flow: the GRPO reward-weight and KL sweeps, every point a DVC experiment, all in one MLflow experiment.

Each point is ``dvc exp run --temp -S ...`` of the default pipeline (so ``grpo``, the default variant, reruns with
the point's weights or beta; upstream stages stay cached) with ``tracking.experiment`` set to one sweep
experiment, so the MLflow UI compares every point's curves side by side and ``dvc exp show`` lists them as
experiments. ``--temp`` runs each point in its own temporary copy of the committed workspace: a point starts from
the committed params plus its own ``-S`` overrides only (without it ``dvc exp run`` leaves each point applied in
the workspace and the next point inherits it: the KL points trained with the last weight point's weights). The
evaluate run logs the ``grpo`` and ``rewards`` params it evaluated, so MLflow's compare view lines weights and
KL up against the metrics.

Every point logs into the repository's own MLflow store: ``tracking.uri`` of params.yaml resolved against this
repository and passed down as ``MLFLOW_TRACKING_URI`` (a relative ``sqlite:///`` uri resolves against the nearest
``dvc.yaml``, which inside ``--temp`` is the temporary copy: its runs went with the copy). An
``MLFLOW_TRACKING_URI`` already set (a tracking server) is kept.

The committed params are a point too (the paper's 1:2:2:5 with beta 0.01): with nothing changed DVC would find
every stage cached and run nothing for it, so that point runs with ``--force --downstream grpo``: GRPO and every
stage after it rerun into the sweep experiment, the upstream stages (world, data, SFT) come from the DVC cache (run
``dvc repro`` once first). The beta point that equals it (the committed beta with the committed weights) is the
same experiment and runs once, as the weight point.

Run::

    python -m flows.sweep                                  # the paper's weights 1:2:2:5, 1:1:1:7 + the KL sweep
    python -m flows.sweep --dry-run                        # print the dvc commands only
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from prefect import flow, get_run_logger, task

REPO_ROOT = Path(__file__).resolve().parents[1]

# format : perception : prediction : planning. Paper 1:2:2:5 and its 1:1:1:7 ablation; the authors' later release
# 0.1:0.1:0.1:0.7. KL: the paper's 0.01, none (collapse study), the release's 1e-3, a stronger 0.04.
WEIGHTS = ((1.0, 2.0, 2.0, 5.0), (1.0, 1.0, 1.0, 7.0), (0.1, 0.1, 0.1, 0.7))
BETAS = (0.0, 0.001, 0.01, 0.04)
COMPONENTS = ("format", "perception", "prediction", "planning")


def sweep_points(
    weights=WEIGHTS,
    betas=BETAS,
    experiment: str = "autodrive-p3-grpo-sweep",
    committed: tuple[tuple[float, ...], float] | None = None,
) -> list[list[str]]:
    """``dvc exp run`` argument lists: one per weight set (beta from params), one per beta (weights from params).

    ``committed`` is (weights, beta) of params.yaml: the point equal to it is forced from ``grpo`` on (DVC would
    skip it as cached) and listed once (its beta twin is left out).

    >>> pts = sweep_points(weights=[(1, 1, 1, 7)], betas=[0.0])
    >>> pts[0][:5]
    ['exp', 'run', '--temp', '-n', 'grpo-w1-1-1-7']
    >>> pts[1][-1]
    'grpo.trainer.beta=0.0'
    >>> pts = sweep_points(weights=[(1, 2, 2, 5)], betas=[0.0, 0.01], committed=((1, 2, 2, 5), 0.01))
    >>> [p[4] for p in pts], pts[0][-3:]
    (['grpo-w1-2-2-5', 'grpo-beta0'], ['--force', '--downstream', 'grpo'])
    """
    same_w = tuple(map(float, committed[0])) if committed is not None else None
    same_b = float(committed[1]) if committed is not None else None
    out = []
    for w in weights:
        name = "grpo-w" + "-".join(f"{x:g}" for x in w)
        sets = [f"rewards.weights.{c}={x}" for c, x in zip(COMPONENTS, w, strict=True)]
        force = ["--force", "--downstream", "grpo"] if tuple(map(float, w)) == same_w else []
        out.append(["exp", "run", "--temp", "-n", name, "-S", f"tracking.experiment={experiment}", *_flags(sets),
                    *force])  # fmt: skip
    for b in betas:
        if float(b) == same_b and same_w in {tuple(map(float, w)) for w in weights}:
            continue  # the committed point, already run as its weight point
        sets = [f"grpo.trainer.beta={float(b)}"]
        name = f"grpo-beta{b:g}"
        force = ["--force", "--downstream", "grpo"] if float(b) == same_b else []
        out.append(["exp", "run", "--temp", "-n", name, "-S", f"tracking.experiment={experiment}", *_flags(sets),
                    *force])  # fmt: skip
    return out


def committed_point(root: Path = REPO_ROOT) -> tuple[tuple[float, ...], float]:
    """(weights, beta) of the repository's params.yaml (format, perception, prediction, planning; grpo beta)."""
    from autodrive_p3.config import load_params

    params = load_params(root / "params.yaml")
    return tuple(float(getattr(params.rewards.weights, c)) for c in COMPONENTS), float(params.grpo.trainer["beta"])


def point_env(root: Path = REPO_ROOT, environ: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a point's ``dvc exp run``: ``MLFLOW_TRACKING_URI`` pinned to this repository's store."""
    from autodrive_p3.config import load_params
    from autodrive_p3.tracking import resolve_uri

    env = dict(os.environ if environ is None else environ)
    if "MLFLOW_TRACKING_URI" not in env:
        env["MLFLOW_TRACKING_URI"] = resolve_uri(load_params(root / "params.yaml").tracking.uri, root)
    return env


def _flags(sets: list[str]) -> list[str]:
    return [x for s in sets for x in ("-S", s)]


@task(retries=1, retry_delay_seconds=10, task_run_name="dvc-{args[4]}")
def run_point(args: list[str], root: Path = REPO_ROOT) -> str:
    logger = get_run_logger()
    cmd = [sys.executable, "-m", "dvc", *args]
    logger.info("running %s", " ".join(cmd))
    env = point_env(root)
    logger.info("MLflow store: %s", env["MLFLOW_TRACKING_URI"])
    proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-4000:]}")
    return args[4]


@flow(name="autodrive-p3-grpo-sweep", log_prints=True)
def sweep(dry_run: bool = False, experiment: str = "autodrive-p3-grpo-sweep") -> list[str]:
    """Run every sweep point one after another (one GPU job at a time); returns the experiment names."""
    points = sweep_points(experiment=experiment, committed=committed_point())
    if dry_run:
        for p in points:
            print("dvc", " ".join(p))
        return [p[4] for p in points]
    return [run_point(p) for p in points]


if __name__ == "__main__":
    sweep(dry_run="--dry-run" in sys.argv[1:])
