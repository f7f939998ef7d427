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

build_data:
  nuscenes_version: v1.0-p3synth  # version folder under data/world/nuscenes (real data: v1.0-trainval)
  nuscenes_splits:                # P3 split -> nuscenes-devkit split (create_splits_scenes) or "all"
    train: train                  # the paper trains on nuScenes train ...
    test: val                     # ... and tests on nuScenes val
  navsim_splits:                  # P3 split -> data/world/navsim/navsim_logs/<folder>
    train: trainval
    test: test
  navsim_frame_interval: 1        # every n-th eligible NAVSIM frame is a sample (navtest uses 1)
  large_vehicle_length_m: 6.5     # NAVSIM has one "vehicle" class: longer boxes are labelled truck
  jpeg_quality: 90                # stored 448x252 / 672x168 model-input frames
  workers: 1                      # processes building nuScenes scenes in parallel (same output for any value)
  command:
    lateral_m: 2.0                # |x| at 3 s >= this: right (x > 0) / left (x < 0), as ST-P3
    stop_distance_m: 1.0          # ego moves less than this in 3 s: stop
  keyobjects:
    max_distance_m: 40.0          # farther objects are never key
    min_visibility: 2             # nuScenes visibility level 1..4 (1 = 0-40 % visible) kept from here up
    min_box_px: 4.0               # both sides of the clipped 2D box (stored-frame pixels)
    corridor_half_width_m: 2.5    # key if within this of the ego's own future path ...
    corridor_ahead_m: 10.0        # ... extended this far beyond its last point
    approach_gap_m: 4.0           # key if it comes this close to the ego within the horizon
    vru_distance_m: 15.0          # pedestrians, bicycles, motorcycles closer than this are key
    max_objects: 6                # at most this many per frame, nearest first
  action:
    stop_distance_m: 1.0          # an object moving less than this in 3 s stops
    turn_yaw_rad: 0.35            # heading change (~20 deg) beyond which it turns left/right
    lateral_m: 2.0                # lateral offset at 3 s (its own frame) beyond which it turns

dataset_report:
  paper_column: auto  # auto: show the paper's appendix numbers only for real nuScenes / NAVSIM data
  near_m: 10.0        # NAVSIM key-object position bins: Near <= near_m < Middle <= middle_m < Far
  middle_m: 25.0
