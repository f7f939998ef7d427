#!/usr/bin/env bash
# One Prefect flow run as a Slurm job (submitted by infra/slurm/submit.sh with the job's P3_* settings). This runs
# on the first node; `dvc repro` there starts each training stage through `python -m autodrive_p3.launch`, which
# sees P3_FANOUT=srun and runs `srun` over all nodes, each node one `accelerate launch` with its machine rank.
set -euo pipefail
P3_MAIN_PROCESS_IP=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)
export P3_MAIN_PROCESS_IP
export P3_NUM_PROCESSES=$((P3_NUM_MACHINES * P3_GPUS_PER_NODE))
exec .venv/bin/prefect flow-run execute "$PREFECT__FLOW_RUN_ID"
