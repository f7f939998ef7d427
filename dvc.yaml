stages:
  world:
    cmd: python -m stages.world
    deps:
      - stages/world.py
      - src/autodrive_p3/world
    params:
      - common.seed
      - world
    outs:
      - ${common.data_dir}/world/nuscenes
      - ${common.data_dir}/world/navsim
    metrics:
      - reports/world/metrics.json:
          cache: false
