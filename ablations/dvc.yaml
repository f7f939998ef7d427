# The paper's GRPO ablations, on demand (a plain `dvc repro` runs only the root dvc.yaml, i.e. the default
# variant). Declared here are only those listed in params.yaml `ablations.run` (none by default, so a bare
# `dvc status` after `dvc repro` is clean):
#   one:  dvc exp run -S 'ablations.run=[no_kl]' ablations/dvc.yaml:grpo@no_kl
#   or list them in params.yaml `ablations.run`, then  dvc repro ablations/dvc.yaml
# Variants are defined in params.yaml (grpo.variants; the paper's list grpo.ablations); see docs/grpo.md.
vars:
  - ../params.yaml
stages:
  grpo:
    foreach: ${ablations.run}
    do:
      wdir: ..
      cmd: python -m autodrive_p3.launch stages.grpo ${item}
      deps:
        - stages/grpo.py
        - src/autodrive_p3/launch.py
        - src/autodrive_p3/answer.py
        - src/autodrive_p3/atomic.py
        - src/autodrive_p3/boxes.py
        - src/autodrive_p3/config.py
        - src/autodrive_p3/data/ego_motion.py
        - src/autodrive_p3/data/keyobjects.py
        - src/autodrive_p3/training/grpo.py
        - src/autodrive_p3/training/resume.py
        - src/autodrive_p3/training/publish.py
        - src/autodrive_p3/training/settings.py
        - src/autodrive_p3/rewards
        - src/autodrive_p3/policy
        - src/autodrive_p3/data/prompts.py
        - src/autodrive_p3/data/sources.py
        - src/autodrive_p3/data/store.py
        - src/autodrive_p3/frames.py
        - src/autodrive_p3/metrics
        - src/autodrive_p3/tracking.py
        - src/autodrive_p3/training/sft.py
        - src/autodrive_p3/types.py
        - ${common.models_dir}/sft
        - ${common.data_dir}/p3/nuscenes/samples.parquet
        - ${common.data_dir}/p3/nuscenes/cot.parquet
      params:
        - common.seed
        - sft.mode  # grpo.mode auto on a folder without p3_mode.json
        - rewards
        - evaluate.navsim_cases
        - grpo
        - launch.num_processes  # the global batch: processes x per-device batch
        - launch.config
      outs:
        - ${common.models_dir}/grpo/${item}
        - ${common.models_dir}/grpo-checkpoints/${item}:
            persist: true
            cache: false
        - ${common.reports_dir}/grpo/${item}/curve.csv  # drawn by report (image plots, every variant that ran)
      metrics:
        - ${common.reports_dir}/grpo/${item}/metrics.json:
            cache: false
            persist: true
