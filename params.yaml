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

model:
  base: tiny              # "tiny": build the tiny random Qwen2.5-VL below; else a local Qwen2.5-VL-3B-Instruct folder
  tiny:                   # sizes of the tiny model (embedded default only; ignored for a local folder)
    vocab_size: 2048      # upper bound of the BPE vocabulary trained on the training prompts + answers
    hidden_size: 64       # language model width
    intermediate_size: 128  # language model MLP width
    num_hidden_layers: 2  # language model depth
    num_attention_heads: 4  # head dim 16 (M-RoPE sections derived from it)
    num_key_value_heads: 2  # grouped-query attention, as in Qwen2.5
    max_position_embeddings: 4096  # prompt (~600) + answer tokens fit easily
    vision_depth: 2       # vision transformer blocks (the last one attends globally)
    vision_hidden_size: 32  # vision transformer width
    vision_intermediate_size: 64  # vision MLP width
    vision_num_heads: 2   # vision attention heads
    frame_pixels: 112896  # processor min = max pixels: 448x252 and 672x168 frames are kept unresized

grpo:
  sources: [nuscenes]     # benchmarks in the RL set (paper: one model per benchmark; NAVSIM adds the PDMS term)
  mode: fast              # prompt mode: fast reads samples.parquet, detailed the verified P3-CoT (cot.parquet)
  max_train_samples: 4    # per source; 0 = the whole train split
  eval_samples: 2         # per source, test-split prompts whose reward is measured before and after GRPO; 0 = skip
  collapse_kl: 1.0        # a logged KL above this flags the run as collapsed (no-KL study); the run goes on
  collapse_drop: 0.5      # ... as does a 3-step running-mean reward 50 % below its best
  variant: p3             # what `python -m stages.grpo` and the DVC stage `grpo` (in `dvc repro`) run
  ablations: [planning_only, no_kl, w1117, group4, no_history, image_only]  # ablations/dvc.yaml, on demand
  variants:               # paper ablations: DVC stages grpo@<name>, folders models/grpo/<name>
    p3: {}                # P3-GRPO: rewards.weights (1:2:2:5), trainer below
    planning_only:        # SFT + only-planning GRPO (perception and prediction weights 0)
      weights: {perception: 0.0, prediction: 0.0}
    no_kl:                # the collapse study: no KL term, no reference model
      trainer: {beta: 0.0}
    w1117:                # reward weights 1:1:1:7
      weights: {format: 1.0, perception: 1.0, prediction: 1.0, planning: 7.0}
    group4:               # group size 4 instead of 8
      trainer: {num_generations: 4}
    no_history:           # the prompt's ego history trajectory left empty
      history: false
    image_only:           # the last frame as one image instead of the video clip
      video: false
  trainer:                # trl.GRPOConfig verbatim (paper: AdamW, lr 1e-6, group 8, beta 0.01, batch 256, 5/10 epochs)
    learning_rate: 1.0e-4 # tiny random model: far above the paper's 1e-6 so a few steps visibly move it
    lr_scheduler_type: constant
    optim: adamw_torch
    weight_decay: 0.0
    max_grad_norm: 1.0
    beta: 0.01            # KL weight to the SFT reference (paper 0.01)
    epsilon: 0.2          # PPO clip
    loss_type: grpo       # per-sequence mean, then batch mean (the paper's algorithm)
    scale_rewards: group  # advantage = (R - group mean) / group std (the paper's algorithm)
    num_generations: 8    # group size (paper 8)
    temperature: 1.0      # rollout sampling temperature
    max_completion_length: 48  # tiny: a few steps in seconds; paper scale: 1024 (fast) / 2048 (detailed)
    per_device_train_batch_size: 8  # completions per device and step (1 prompt x 8 here; paper: 256 prompts/step)
    gradient_accumulation_steps: 1
    num_train_epochs: 1
    max_steps: 2          # tiny default: 2 steps; -1 = epochs decide (paper profile)
    logging_steps: 1
    save_strategy: steps
    save_steps: 1         # checkpoint every N steps (resumable; logged to MLflow)
    save_total_limit: 2
    bf16: false           # paper scale: true
    activation_checkpointing: false  # paper scale: true (gradient checkpointing)
    dataloader_num_workers: 0
    dataloader_pin_memory: false  # CPU default; paper scale: true
    use_vllm: false       # paper scale: true, rollouts from `trl vllm-serve` (docs/grpo.md; image prompts only)
    vllm_mode: server     # server: a separate vLLM process (infra/vllm); colocate: same process
    vllm_server_host: 127.0.0.1
    vllm_server_port: 8000
