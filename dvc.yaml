stages:
  cot:
    cmd: python -m stages.cot
    deps:
      - stages/cot.py
      - src/autodrive_p3/data/cot
      - src/autodrive_p3/policy/parse.py
      - src/autodrive_p3/rewards/scores.py
      - ${common.data_dir}/p3/nuscenes/samples.parquet
      - ${common.data_dir}/p3/nuscenes/frames
      - ${common.data_dir}/p3/navsim/samples.parquet
      - ${common.data_dir}/p3/navsim/frames
    params:
      - common.data_dir
      - cot
    outs:
      - reports/cot/report.json:
          cache: false
      - ${common.data_dir}/p3/nuscenes/cot.parquet
      - ${common.data_dir}/p3/nuscenes/cot_fast.parquet
      - ${common.data_dir}/p3/navsim/cot.parquet
      - ${common.data_dir}/p3/navsim/cot_fast.parquet
      - ${common.data_dir}/p3/nuscenes/cot_cache:
          persist: true
          cache: false
      - ${common.data_dir}/p3/navsim/cot_cache:
          persist: true
          cache: false
    metrics:
      - reports/cot/metrics.json:
          cache: false
