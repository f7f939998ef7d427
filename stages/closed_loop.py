"""Stage `closed_loop` (beyond the paper): every policy drives held-out episodes of the reactive synthetic world.

Each episode is a NAVSIM-style scene of ``closed_loop.seed`` (never ``common.seed``, the world every split comes
from) with a route and the world's causes; every 0.5 s the policy answers the prompt evaluation would build from
the rendered clip, ego status and command; its plan is tracked by the PDM scorer's LQR tracker and kinematic
bicycle, and the other agents react (``autodrive_p3.evaluation.closed_loop``, docs/closed-loop.md).

Reads:  ${common.data_dir}/p3/navsim/samples.parquet (train: ego_mlp's fit and a model's generation budget),
        the model folders of ``closed_loop.policies`` under ${common.models_dir}
Writes: reports/closed_loop/{metrics.json (DVC metrics: the headline per policy), all_metrics.json, episodes.json,
        closed_loop.md (the table),
        timings.json (wall clock, untracked), gifs/<policy>_e<episode>.gif} (+ MLflow)
Run:    dvc repro closed_loop   (or: python -m stages.closed_loop; one policy: autodrive-p3 drive MODEL)
"""

from __future__ import annotations

from pathlib import Path

from autodrive_p3.config import Params, flatten, load_params, to_dict
from autodrive_p3.evaluation.closed_loop_run import run_closed_loop
from autodrive_p3.tracking import start_run


def main(params: Params) -> dict[str, float]:
    out = Path(params.common.reports_dir) / "closed_loop"
    samples = Path(params.common.data_dir) / "p3" / "navsim" / "samples.parquet"
    logged = {"closed_loop": to_dict(params.closed_loop), "world": {"navsim": to_dict(params.world.navsim)}}
    with start_run(params.tracking, "closed_loop", logged) as t:
        metrics = flatten(run_closed_loop(params, out, samples))
        t.log_metrics(metrics)
        for name in ("metrics.json", "all_metrics.json", "episodes.json", "closed_loop.md"):
            t.log_artifact(out / name)
        for gif in sorted((out / "gifs").glob("*.gif")):
            t.log_artifact(gif, "gifs")
    return metrics


if __name__ == "__main__":
    main(load_params())
