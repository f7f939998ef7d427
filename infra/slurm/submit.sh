#!/usr/bin/env bash
# The Prefect `gpu` pool on Slurm (infra/prefect/gpu-slurm.json): a process worker on a login node runs this for
# each flow run, in the checkout on the shared file system. sbatch --wait holds the flow run's process until the
# job ends, so its exit status is the flow run's. The flow runs on the first node (infra/slurm/flow-run.sbatch);
# the training stages fan out over every node with srun (P3_FANOUT=srun, src/autodrive_p3/launch.py).
# Usage: infra/slurm/submit.sh NODES GPUS_PER_NODE PARTITION TIME ACCELERATE_CONFIG PORT
set -euo pipefail
nodes=$1 gpus=$2 partition=$3 time=$4 config=$5 port=$6
mkdir -p logs/slurm
exec sbatch --wait --parsable \
  --nodes "$nodes" --ntasks-per-node 1 --gpus-per-node "$gpus" --exclusive \
  --partition "$partition" --time "$time" \
  --job-name "autodrive-p3-${PREFECT__FLOW_RUN_ID:-manual}" --output "logs/slurm/%j.out" \
  --export "ALL,P3_NUM_MACHINES=$nodes,P3_GPUS_PER_NODE=$gpus,P3_CONFIG=$config,P3_MAIN_PROCESS_PORT=$port,P3_FANOUT=srun" \
  infra/slurm/flow-run.sbatch
