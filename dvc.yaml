stages:
  base_model:
    cmd: python -m stages.base_model
    deps:
      - stages/base_model.py
      - src/autodrive_p3/policy/tiny.py
      - src/autodrive_p3/policy/model.py
      - src/autodrive_p3/data/prompts.py
      - ${common.data_dir}/p3/nuscenes/samples.parquet
      - ${common.data_dir}/p3/navsim/samples.parquet
    params:
      - common.seed
      - model
      - sft.sources
    outs:
      - ${common.models_dir}/base
    metrics:
      - ${common.reports_dir}/base_model/metrics.json:
          cache: false
