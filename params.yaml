# AutoDrive-P3 pipeline parameters: the only source of hyperparameters and paths.
# The shipped values are the *embedded default* (a synthetic world and a tiny Qwen2.5-VL, minutes on 2 CPU cores).
# Paper scale: `dvc exp run $(autodrive-p3 profile infra/profiles/paper.yaml)` (see README).
# Override one value: `dvc exp run -S section.key=value`. Every key is checked by src/autodrive_p3/config.py.

common:
  seed: 0               # one seed for world generation, data splits, model init and training
  data_dir: data        # DVC outputs: synthetic world (data/world) and P3 samples (data/p3)
  models_dir: models    # DVC outputs: model folders
  reports_dir: reports  # DVC metrics, plots and paper-style tables

tracking:
  uri: sqlite:///mlruns/mlflow.db  # relative to the repo root; MLFLOW_TRACKING_URI overrides
  experiment: autodrive-p3
  registered_model: autodrive-p3   # model registry name used by checkpoint promotion

world:
  scale: default          # default: the sizes below; paper: 850 nuScenes scenes x 40 key frames, 1382 NAVSIM logs x 97
  version: v1.0-p3synth   # nuScenes version folder under data/world/nuscenes
  supersample: 1          # anti-aliasing: render at N x resolution and downscale (1 = off)
  jpeg_quality: 90
  workers: 1              # processes building scenes in parallel (output is identical for any value)
  nuscenes:
    scenes: 8             # scene names come from the devkit's train / val lists (val = our test split)
    keyframes: 20         # 2 Hz key frames per scene (real nuScenes: ~40)
    width: 448            # CAM_FRONT size; intrinsics keep the real camera's field of view
    height: 252
    lanes_min: 1          # lanes per direction
    lanes_max: 2
    speed_limit: [8.0, 14.0]  # m/s
    traffic_density: 1.5  # moving vehicles per 100 m of lane
    parked_density: 3.0   # parked cars per 100 m of shoulder
    pedestrian_density: 2.5  # pedestrians per 100 m of sidewalk
    cyclist_rate: 0.2     # probability of a cyclist / motorcyclist ahead in the ego lane
    command_mix: {left: 0.07, right: 0.08, stop: 0.27, straight: 0.58}  # ego intention per scene, tuned so frame commands land near the appendix
    test_fraction: 0.25   # share of scenes in the devkit val split
  navsim:
    scenes: 4             # logs; each frame with 3 s of history and 5 s of future is a scene token (metric case)
    keyframes: 20         # 2 Hz frames per log
    width: 480            # per camera: 1/4 of nuPlan's 1920x1080 (crop fractions stay the real ones)
    height: 270
    lanes_min: 2
    lanes_max: 3
    speed_limit: [10.0, 15.0]
    traffic_density: 4.5
    parked_density: 5.0
    pedestrian_density: 3.0
    cyclist_rate: 0.5
    command_mix: {left: 0.4, right: 0.24, stop: 0.06, straight: 0.3}  # tuned like nuScenes' (NAVSIM appendix)
    test_fraction: 0.25   # share of logs under navsim_logs/test (the rest: trainval)
