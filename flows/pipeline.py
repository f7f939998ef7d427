"""Prefect flow that runs the DVC pipeline stage by stage.

DVC owns the graph and the caching; Prefect owns scheduling, retries and (later) deployments onto GPU work pools.
Each task runs ``dvc repro <stage>``: an up-to-date stage (and upstream) is a cheap no-op, so a failed stage is
retried by Prefect without redoing finished work.

Run locally, no server needed (Prefect starts a temporary one)::

    python -m flows.pipeline                  # the whole graph in dvc.yaml order
    python -m flows.pipeline world build_data # just these stages (and whatever they depend on)

``make prefect-ui`` starts a local server on 127.0.0.1:4200 to watch runs.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from prefect import flow, get_run_logger, task

REPO_ROOT = Path(__file__).resolve().parents[1]


def dvc_stages(root: Path = REPO_ROOT) -> list[str]:
    """Stage names in dvc.yaml order (dvc.yaml is written upstream first)."""
    out = subprocess.run(
        [sys.executable, "-m", "dvc", "stage", "list", "--name-only"],
        cwd=root,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return [line.strip() for line in out.splitlines() if line.strip()]


@task(retries=2, retry_delay_seconds=10, task_run_name="dvc-repro-{stage}")
def repro_stage(stage: str, root: Path = REPO_ROOT) -> str:
    """``dvc repro <stage>``; raises (so Prefect retries) when DVC fails."""
    logger = get_run_logger()
    cmd = [sys.executable, "-m", "dvc", "repro", stage]
    logger.info("running %s", " ".join(cmd))
    proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True)
    if proc.stdout:
        logger.info(proc.stdout[-4000:])
    if proc.returncode != 0:
        raise RuntimeError(f"dvc repro {stage} failed ({proc.returncode}):\n{proc.stderr[-4000:]}")
    return stage


@flow(name="autodrive-p3-pipeline", log_prints=True)
def pipeline(
    stages: list[str] | None = None, root: str | None = None, retries: int = 2, retry_delay_s: float = 10.0
) -> list[str]:
    """Run ``stages`` (default: every stage of dvc.yaml) one after another, in the given order.

    A stage that fails is retried ``retries`` times, ``retry_delay_s`` apart (transient node or I/O failures);
    a stage that keeps failing fails the flow and nothing after it runs.
    """
    root_path = Path(root) if root else REPO_ROOT
    order = stages or dvc_stages(root_path)
    run = repro_stage.with_options(retries=retries, retry_delay_seconds=retry_delay_s)
    return [run(stage, root_path) for stage in order]


if __name__ == "__main__":
    pipeline(sys.argv[1:] or None)
