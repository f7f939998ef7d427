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
