# Prefect 3 deployments of the pipeline's flows (docs/multi-node.md). `make prefect-deploy` creates the work pools
# (infra/prefect/*.json) and these deployments against PREFECT_API_URL; `make prefect-worker` serves a pool.
#   local: a process worker on this machine (the embedded default, the two-node test on 127.0.0.1)
#   gpu:   the GPU cluster; infra/prefect/gpu-kubernetes.json (an Indexed Job, 8 GPUs per pod) or
#          infra/prefect/gpu-slurm.json (sbatch + srun) as its base job template (GPU_POOL_TYPE in the Makefile)
# The flow runs in the checkout the worker sees: P3_REPO_DIR (this checkout for `local`; P3_GPU_REPO_DIR, the
# checkout on the cluster's shared volume, for `gpu`), both filled in by `make prefect-deploy`.
name: autodrive-p3
prefect-version: 3.9.4

build: null
push: null
pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $P3_REPO_DIR }}"

deployments:
  - name: pipeline
    description: The whole `dvc repro`, stage by stage (flows/pipeline.py), nightly once its schedule is resumed.
    entrypoint: flows/pipeline.py:pipeline
    parameters: {}
    tags: [autodrive-p3, pipeline]
    work_pool:
      name: local
      job_variables: {}
    schedules:
      - cron: "0 2 * * *"  # nightly at 02:00; created paused: `prefect deployment schedule resume` turns it on
        timezone: UTC
        active: false

  - name: stage
    description: One stage (`dvc repro <stage>`) on `nodes` machines x `processes_per_node` processes.
    entrypoint: flows/pipeline.py:stage
    parameters:
      stage: sft
    tags: [autodrive-p3, stage]
    work_pool:
      name: gpu
      job_variables:
        nodes: 1            # the job's machines (Indexed Job pods / Slurm nodes): --job-variable nodes=4
        gpus_per_node: 8
    pull:
      - prefect.deployments.steps.set_working_directory:
          directory: "{{ $P3_GPU_REPO_DIR }}"

  - name: stage-local
    description: One stage on this machine; nodes > 1 starts every node here on 127.0.0.1 (the two-node test).
    entrypoint: flows/pipeline.py:stage
    parameters:
      stage: sft
    tags: [autodrive-p3, stage]
    work_pool:
      name: local
      job_variables: {}

  - name: sweep
    description: The GRPO weight / KL sweep as DVC experiments (flows/sweep.py).
    entrypoint: flows/sweep.py:sweep
    parameters: {}
    tags: [autodrive-p3, sweep]
    work_pool:
      name: local
      job_variables: {}

  - name: reproduce
    description: The paper reproduction (seeds x P3-GRPO and its ablations, flows/reproduce.py).
    entrypoint: flows/reproduce.py:reproduce
    parameters: {}
    tags: [autodrive-p3, reproduce]
    work_pool:
      name: local
      job_variables: {}
