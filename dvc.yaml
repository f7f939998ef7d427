stages:
  grpo:  # the default variant (grpo.variant, P3-GRPO); the ablations are on demand in ablations/dvc.yaml
    cmd: python -m stages.grpo
    deps:
      - stages/grpo.py
      - src/autodrive_p3/training/grpo.py
      - src/autodrive_p3/rewards
      - src/autodrive_p3/policy
      - src/autodrive_p3/data/prompts.py
      - ${common.models_dir}/sft
      - ${common.data_dir}/p3/nuscenes/samples.parquet
    params:
      - common.seed
      - grpo
    outs:
      - ${common.models_dir}/grpo/${grpo.variant}
      - ${common.models_dir}/grpo-checkpoints/${grpo.variant}:
          persist: true
          cache: false
    metrics:
      - ${common.reports_dir}/grpo/${grpo.variant}/metrics.json:
          cache: false
    plots:
      - ${common.reports_dir}/grpo/${grpo.variant}/curve.csv:
          x: step
          y: reward/total
          cache: false
