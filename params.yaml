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

rewards:               # P3-GRPO rewards (src/autodrive_p3/rewards); the evaluation reuses the same scores
  weights:             # paper: format:perception:prediction:planning = 1:2:2:5
    format: 1.0
    perception: 2.0
    prediction: 2.0
    planning: 5.0
    pdms: 5.0          # NAVSIM only: PDM score added to the planning term (AutoVLA), same weight as planning
  l2_max: 5.0          # m; planning reward 2/(1+exp(clip(L2, 0, l2_max))); floor 0.013 at 5 m (paper gives no value)
  iou_threshold: 0.5   # Hungarian-matched box pairs count as true positives at IoU >= this
  format_gate: true    # format reward 0 zeroes every other reward (as in the authors' release)
  pdms_version: v1     # v1 (PDMS, navsim v1.1) or v2 (EPDMS) for the NAVSIM planning term

cot:                   # P3-CoT synthesis (stages/cot.py, src/autodrive_p3/data/cot)
  teacher: template    # template (offline, from the labels) | openai (an OpenAI-compatible server, see infra/vllm)
  sources: [nuscenes, navsim]
  splits: [train]      # CoT is training data; evaluation reads samples.parquet
  max_attempts: 3      # teacher calls per stage and sample before dropping it
  iou_threshold: 0.5   # teacher answer boxes must match the labels one to one at this IoU
  trajectory_tol_m: 0.1  # every teacher waypoint within this distance of the label (m)
  openai:
    base_url: http://127.0.0.1:8000/v1    # `vllm serve` of infra/vllm/teacher.yaml
    model: Qwen/Qwen2.5-VL-72B-Instruct   # served model name (--served-model-name)
    api_key_env: OPENAI_API_KEY           # env var with the key ("" for none); never logged
    temperature: 0.7     # > 0 so a regeneration draws a different chain
    max_tokens: 1536
    timeout_s: 300
    concurrency: 16      # requests in flight
    max_retries: 4       # on 429 / 5xx / timeout / connection error
    backoff_s: 2.0       # first backoff, doubles per retry
