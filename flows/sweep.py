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
every stage cached and run nothing for it, so that point names GRPO and every stage after it, in the graph's
order, with ``--single-item --force``: those rerun into the sweep experiment, the upstream stages (world, data, SFT)
come from the DVC cache (run ``dvc repro`` once first). Not ``--force --downstream grpo``: inside ``--temp`` DVC
checks out only the targets and their dependencies, so evaluate's other inputs (``models/adaptive``, not upstream of
GRPO) were missing and the point failed ("dependency 'models/adaptive' does not exist").
The beta point that equals it (the committed beta with the committed weights) is the
same experiment and runs once, as the weight point.

Run::

    python -m flows.sweep                                  # the paper's weights 1:2:2:5, 1:1:1:7 + the KL sweep
    python -m flows.sweep --dry-run                        # print the dvc commands only
    python -m flows.sweep --summarize                      # reports/sweep/ from the MLflow runs only
    python -m flows.sweep --only grpo-w1-2-2-5 grpo-beta0  # some points (names as --dry-run shows)

After the points (or with ``--summarize``) the flow writes ``reports/sweep/summary.md`` and ``summary.json``: one
row per point (the newest finished ``grpo-p3`` and ``evaluate`` runs tagged with its DVC experiment name), its
weights and beta as logged, the peak KL to the reference over the training steps, the held-out reward
components before and after GRPO (on ``grpo.eval_split``), and the test metrics of ``grpo/p3``. Generated from
the runs, never typed.
"""

from __future__ import annotations

import json
import math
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


def downstream_of(stage: str = "grpo", root: Path = REPO_ROOT) -> list[str]:
    """``stage`` and every stage that depends on it, directly or not, dependencies first (DVC's own graph)."""
    import networkx as nx
    from dvc.repo import Repo

    with Repo(str(root)) as repo:
        graph = repo.index.graph  # an edge A -> B: stage A depends on B
        start = next(s for s in graph.nodes if s.addressing == stage)
        nodes = nx.ancestors(graph, start) | {start}
        return [s.addressing for s in reversed(list(nx.topological_sort(graph.subgraph(nodes))))]


def sweep_points(
    weights=WEIGHTS,
    betas=BETAS,
    experiment: str = "autodrive-p3-grpo-sweep",
    committed: tuple[tuple[float, ...], float] | None = None,
    rerun: list[str] | None = None,
) -> list[list[str]]:
    """``dvc exp run`` argument lists: one per weight set (beta from params), one per beta (weights from params).

    ``committed`` is (weights, beta) of params.yaml: the point equal to it reruns the stages ``rerun`` (default
    :func:`downstream_of` ``grpo``) with ``--single-item --force`` (DVC would skip it as cached) and is listed once
    (its beta twin is left out).

    >>> pts = sweep_points(weights=[(1, 1, 1, 7)], betas=[0.0])
    >>> pts[0][:5]
    ['exp', 'run', '--temp', '-n', 'grpo-w1-1-1-7']
    >>> pts[1][-1]
    'grpo.trainer.beta=0.0'
    >>> pts = sweep_points(weights=[(1, 2, 2, 5)], betas=[0.0, 0.01], committed=((1, 2, 2, 5), 0.01),
    ...                    rerun=["grpo", "evaluate"])
    >>> [p[4] for p in pts], pts[0][-4:]
    (['grpo-w1-2-2-5', 'grpo-beta0'], ['--single-item', '--force', 'grpo', 'evaluate'])
    """
    same_w = tuple(map(float, committed[0])) if committed is not None else None
    same_b = float(committed[1]) if committed is not None else None
    if committed is not None and rerun is None:
        rerun = downstream_of("grpo")
    out = []
    for w in weights:
        name = "grpo-w" + "-".join(f"{x:g}" for x in w)
        sets = [f"rewards.weights.{c}={x}" for c, x in zip(COMPONENTS, w, strict=True)]
        force = ["--single-item", "--force", *rerun] if tuple(map(float, w)) == same_w else []
        out.append(["exp", "run", "--temp", "-n", name, "-S", f"tracking.experiment={experiment}", *_flags(sets),
                    *force])  # fmt: skip
    for b in betas:
        if float(b) == same_b and same_w in {tuple(map(float, w)) for w in weights}:
            continue  # the committed point, already run as its weight point
        sets = [f"grpo.trainer.beta={float(b)}"]
        name = f"grpo-beta{b:g}"
        force = ["--single-item", "--force", *rerun] if float(b) == same_b else []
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
        env["MLFLOW_TRACKING_URI"] = resolve_uri(load_params(root / "params.yaml").tracking.uri, root, env)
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
    log = root / "logs" / "sweep" / f"{args[4]}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("w") as f:  # the point's whole output (progress bars included), kept for a post-mortem
        proc = subprocess.run(cmd, cwd=root, stdout=f, stderr=subprocess.STDOUT, text=True, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}); whole output: {log}\n{error_tail(log)}")
    return args[4]


def error_tail(log: Path, lines: int = 40) -> str:
    """The last ``lines`` lines of a point's output without progress bars (tqdm's ``\\r`` redraws and ``it/s]``
    lines filled the 4,000 characters an error message kept, hiding the traceback)."""
    text = log.read_text(errors="replace").replace("\r", "\n")
    kept = [ln for ln in text.splitlines() if ln.strip() and "it/s]" not in ln and "s/it]" not in ln]
    return "\n".join(kept[-lines:])


# (benchmark, metric) of grpo/p3 in the evaluate run, the column it becomes
TEST_METRICS = (
    ("nuscenes", "stp3/l2_avg"),
    ("nuscenes", "stp3/collision_avg"),
    ("nuscenes", "perception"),
    ("nuscenes", "prediction"),
    ("nuscenes", "unparsable_rate"),
    ("navsim", "pdms_v1"),
    ("navsim", "epdms_v2"),
    ("navsim", "unparsable_rate"),
)
HELD_OUT = ("format", "perception", "prediction", "planning")


def _point_name(data) -> str:
    """The run's DVC experiment (tag ``p3.dvc_experiment``); for runs made before that tag, a name built from the
    weights and beta the run logged (``w1-2-2-5-beta0``: not a :func:`sweep_points` name, which the run cannot
    tell)."""
    if data.tags.get("p3.dvc_experiment"):
        return data.tags["p3.dvc_experiment"]
    w = "-".join(f"{float(data.params.get(f'rewards.weights.{c}', 'nan')):g}" for c in COMPONENTS)
    return f"w{w}-beta{float(data.params.get('grpo.trainer.beta', 'nan')):g}"


def point_rows(uri: str, experiment: str, model: str = "grpo/p3") -> list[dict]:
    """One row per sweep point found in ``experiment`` of the store at ``uri`` (see the module docstring)."""
    import mlflow

    client = mlflow.MlflowClient(uri)
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        raise SystemExit(f"{uri}: no MLflow experiment {experiment!r} (run the sweep first)")
    newest: dict[tuple[str, str], object] = {}
    for run in client.search_runs([exp.experiment_id], "attributes.status = 'FINISHED'", order_by=["start_time ASC"]):
        if run.info.run_name in {"grpo-p3", "evaluate"}:
            newest[(_point_name(run.data), run.info.run_name)] = run  # later runs of a point replace earlier ones
    rows = []
    for name in sorted({n for n, _ in newest}):
        grpo, evaluate = newest.get((name, "grpo-p3")), newest.get((name, "evaluate"))
        params = (evaluate or grpo).data.params
        row: dict = {
            "point": name,
            "weights": [float(params.get(f"rewards.weights.{c}", "nan")) for c in COMPONENTS],
            "beta": float(params.get("grpo.trainer.beta", "nan")),
            "grpo_run": grpo.info.run_id if grpo else None,
            "evaluate_run": evaluate.info.run_id if evaluate else None,
        }
        if grpo:
            kl = [m.value for m in client.get_metric_history(grpo.info.run_id, "kl")]
            row["peak_kl"] = max(kl) if kl else None
            m = grpo.data.metrics
            for c in HELD_OUT:
                row[f"held_out/{c}"] = [m.get(f"final/before/{c}"), m.get(f"final/after/{c}")]
        if evaluate:
            for bench, key in TEST_METRICS:
                row[f"{bench}/{key}"] = evaluate.data.metrics.get(f"{model}/{bench}/{key}")
        rows.append(row)
    return rows


def _cell(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "not run"
    if isinstance(v, list):
        return " -> ".join(_cell(x) for x in v)
    return f"{v:.4g}"


def summary_markdown(rows: list[dict], uri: str, experiment: str) -> str:
    """The sweep table: a row per point; a cell whose run is missing says "not run"."""
    cols = ["peak_kl", *(f"held_out/{c}" for c in HELD_OUT), *(f"{b}/{k}" for b, k in TEST_METRICS)]
    lines = [
        "# GRPO sweep: reward weights and KL",
        "",
        f"Generated by `python -m flows.sweep --summarize` from MLflow experiment `{experiment}` ({uri}): per point",
        "(DVC experiment) the newest finished `grpo-p3` and `evaluate` runs. Weights are format : perception :",
        "prediction : planning; `held_out/*` is the held-out reward component (`grpo.eval_split`) before -> after",
        "GRPO; the other metrics are grpo/p3 on the test split (collision in %, L2 in m).",
        "",
        "| point | weights | beta | " + " | ".join(cols) + " |",
        "|---|---|---|" + "---|" * len(cols),
    ]
    for r in rows:
        w = ":".join(f"{x:g}" for x in r["weights"])
        lines.append(f"| {r['point']} | {w} | {r['beta']:g} | " + " | ".join(_cell(r.get(c)) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def summarize(experiment: str = "autodrive-p3-grpo-sweep", root: Path = REPO_ROOT) -> Path:
    """Write ``reports/sweep/summary.md`` and ``summary.json`` under ``root`` from the sweep's MLflow runs."""
    uri = point_env(root)["MLFLOW_TRACKING_URI"]
    rows = point_rows(uri, experiment)
    out = root / "reports" / "sweep"
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps({"experiment": experiment, "points": rows}, indent=2) + "\n")
    (out / "summary.md").write_text(summary_markdown(rows, uri, experiment))
    return out / "summary.md"


def select_points(points: list[list[str]], only: list[str] | None) -> list[list[str]]:
    """The points named in ``only`` (all when empty), in the sweep's order; an unknown name is refused."""
    if not only:
        return points
    unknown = sorted(set(only) - {p[4] for p in points})
    if unknown:
        raise SystemExit(f"--only: unknown point(s) {unknown}; the points are {[p[4] for p in points]}")
    return [p for p in points if p[4] in only]


@flow(name="autodrive-p3-grpo-sweep", log_prints=True)
def sweep(
    dry_run: bool = False, experiment: str = "autodrive-p3-grpo-sweep", only: list[str] | None = None
) -> list[str]:
    """Run the sweep points one after another (one GPU job at a time), then summarize; returns the point names.

    ``only``: the names of the points to run (e.g. ``grpo-w1-2-2-5 grpo-beta0``), in the sweep's order."""
    points = select_points(sweep_points(experiment=experiment, committed=committed_point()), only)
    if dry_run:
        for p in points:
            print("dvc", " ".join(p))
        return [p[4] for p in points]
    names = [run_point(p) for p in points]
    print(f"wrote {summarize(experiment)}")
    return names


def main(argv: list[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m flows.sweep", description=__doc__.split("\n\n")[0])
    ap.add_argument("--dry-run", action="store_true", help="print the dvc commands only")
    ap.add_argument("--summarize", action="store_true", help="write reports/sweep/ from the MLflow runs only")
    ap.add_argument("--only", nargs="+", metavar="POINT", help="run these points only (names as --dry-run shows)")
    args = ap.parse_args(argv)
    if args.summarize:
        print(f"wrote {summarize()}")
    else:
        sweep(dry_run=args.dry_run, only=args.only)


if __name__ == "__main__":
    main()
