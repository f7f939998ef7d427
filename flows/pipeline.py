"""Prefect flow that runs the DVC pipeline stage by stage.

DVC owns the graph and the caching; Prefect owns scheduling, retries and (later) deployments onto GPU work pools.
Each task runs ``dvc repro <stage>``: an up-to-date stage (and upstream) is a cheap no-op, so a failed stage is
retried by Prefect without redoing finished work.

Run locally, no server needed (Prefect starts a temporary one)::

    python -m flows.pipeline                  # the whole graph in dvc.yaml order
    python -m flows.pipeline world build_data # just these stages (and whatever they depend on)

``make prefect-ui`` starts a local server (127.0.0.1:4200, ``PREFECT_PORT`` for another) to watch runs;
prefect.yaml deploys these flows onto the ``local`` and ``gpu`` work pools (docs/multi-node.md).
"""

from __future__ import annotations

import os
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


def _stream(cmd: list[str], root: Path, env: dict[str, str] | None, logger) -> tuple[int, list[str]]:
    """Run ``cmd``, each output line into the task's log as it comes (the UI shows a stage's log live)."""
    proc = subprocess.Popen(
        cmd, cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
    )
    tail: list[str] = []
    assert proc.stdout is not None
    for line in proc.stdout:
        line = line.rstrip()
        logger.info(line)
        tail = [*tail[-199:], line]
    return proc.wait(), tail


@task(retries=2, retry_delay_seconds=10, task_run_name="dvc-repro-{stage}")
def repro_stage(stage: str, root: Path = REPO_ROOT, env: dict[str, str] | None = None) -> str:
    """``dvc repro <stage>``, its output streamed into the task's log; raises (so Prefect retries) when DVC fails.

    ``env`` (e.g. ``P3_NUM_MACHINES``, read by autodrive_p3.launch) is added to this process's environment.
    """
    logger = get_run_logger()
    cmd = [sys.executable, "-m", "dvc", "repro", stage]
    logger.info("running %s%s", " ".join(cmd), f" with {env}" if env else "")
    code, tail = _stream(cmd, root, {**os.environ, **env} if env else None, logger)
    if code != 0:
        raise RuntimeError(f"dvc repro {stage} failed ({code}):\n" + "\n".join(tail[-40:]))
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


@flow(name="autodrive-p3-stage", log_prints=True)
def stage(
    stage: str,
    nodes: int | None = None,
    processes_per_node: int | None = None,
    root: str | None = None,
    retries: int = 2,
    retry_delay_s: float = 30.0,
) -> list[str]:
    """``dvc repro <stage>`` on ``nodes`` machines x ``processes_per_node`` processes (a training stage's launch).

    Left out, both come from the job: the Slurm / Kubernetes templates of the ``gpu`` pool set ``P3_NUM_MACHINES``
    and ``P3_GPUS_PER_NODE`` (infra/prefect). On the ``local`` pool ``nodes > 1`` starts every node on this host
    (127.0.0.1): the two-node test. A failed attempt (a killed rank fails the launch) is retried, and the training
    stage resumes from its last checkpoint.
    """
    env: dict[str, str] = {}
    if nodes is not None:
        env["P3_NUM_MACHINES"] = str(nodes)
        if os.environ.get("P3_MAIN_PROCESS_IP", "127.0.0.1") == "127.0.0.1" and nodes > 1:
            env["P3_NODES_HERE"] = "1"  # no scheduler placed the nodes: all of them here
    if processes_per_node is not None:
        env["P3_NUM_PROCESSES"] = str((nodes or int(os.environ.get("P3_NUM_MACHINES", "1"))) * processes_per_node)
    run = repro_stage.with_options(retries=retries, retry_delay_seconds=retry_delay_s)
    return [run(stage, Path(root) if root else REPO_ROOT, env or None)]


if __name__ == "__main__":
    pipeline(sys.argv[1:] or None)
