stages:
  build_data:
    cmd: python -m stages.build_data
    deps:
      - stages/build_data.py
      - src/autodrive_p3/data
      - ${common.data_dir}/world/nuscenes
      - ${common.data_dir}/world/navsim
    params:
      - common.data_dir
      - build_data
    outs:
      - ${common.data_dir}/p3/nuscenes/samples.parquet
      - ${common.data_dir}/p3/nuscenes/occupancy.parquet
      - ${common.data_dir}/p3/nuscenes/frames
      - ${common.data_dir}/p3/navsim/samples.parquet
      - ${common.data_dir}/p3/navsim/frames
    metrics:
      - reports/build_data/metrics.json:
          cache: false
  dataset_report:
    cmd: python -m stages.dataset_report
    deps:
      - stages/dataset_report.py
      - src/autodrive_p3/data/report.py
      - src/autodrive_p3/data/store.py
      - ${common.data_dir}/p3/nuscenes/samples.parquet
      - ${common.data_dir}/p3/navsim/samples.parquet
    params:
      - common.data_dir
      - build_data.nuscenes_version
      - dataset_report
    outs:
      - reports/dataset_report/dataset_report.md:
          cache: false
      - reports/dataset_report/nuscenes.png:
          cache: false
      - reports/dataset_report/navsim.png:
          cache: false
      - reports/dataset_report/nuscenes.json:
          cache: false
      - reports/dataset_report/navsim.json:
          cache: false
    metrics:
      - reports/dataset_report/metrics.json:
          cache: false
