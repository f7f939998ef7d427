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
    hidden_size: 128      # language model width
    intermediate_size: 256  # language model MLP width
    num_hidden_layers: 4  # language model depth (2 x 64 wide learnt the answer format far slower)
    num_attention_heads: 4  # head dim 32 (M-RoPE sections derived from it)
    num_key_value_heads: 2  # grouped-query attention, as in Qwen2.5
    max_position_embeddings: 4096  # prompt (~600) + answer tokens fit easily
    vision_depth: 2       # vision transformer blocks (the last one attends globally)
    vision_hidden_size: 32  # vision transformer width
    vision_intermediate_size: 64  # vision MLP width
    vision_num_heads: 2   # vision attention heads
    frame_pixels: 112896  # processor min = max pixels: 448x252 and 672x168 frames are kept unresized

sft:
  sources: [nuscenes, navsim]  # train one model on both benchmarks' train splits (paper: one model per benchmark)
  mode: fast              # fast: train on labels (samples.parquet); detailed: on the P3-CoT (cot.parquet)
  max_train_samples: 0    # per source; 0 = the whole train split
  register: true          # register the final folder as a version of tracking.registered_model
  trainer:                # trl.SFTConfig verbatim (paper: AdamW, lr 2e-5, batch 8; 1 epoch nuScenes / 2 NAVSIM)
    learning_rate: 3.0e-3 # tiny random model from scratch (paper: 2e-5 from a pretrained 3B; see paper profile)
    lr_scheduler_type: cosine
    warmup_steps: 5
    num_train_epochs: 8     # tiny model: the answer format needs hundreds of steps (paper: 1)
    per_device_train_batch_size: 2  # more updates per epoch on the small embedded train split
    gradient_accumulation_steps: 1
    optim: adamw_torch
    weight_decay: 0.0
    max_grad_norm: 1.0
    max_length: null      # never truncate: visual tokens sit in the prompt
    logging_steps: 1
    save_strategy: steps
    save_steps: 50
    save_total_limit: 2
    bf16: false           # paper scale: true
    activation_checkpointing: false  # TRL defaults to true; off for the tiny model (paper scale: true)
    dataloader_pin_memory: false  # CPU default (paper scale: true)
    dataloader_num_workers: 0

evaluate:
  models: [base, sft, constant_velocity, ego_mlp, gt]  # folders under models_dir, or the baselines
  benchmarks: [nuscenes, navsim]
  mode: fast              # prompt variant given to the models (the SFT mode)
  max_samples: 0          # per benchmark; 0 = the whole test split
  navsim_cases: world/navsim/metric_cases  # p3-metric-case/1 JSONL folder, relative to common.data_dir (or absolute)
  generation:
    backend: hf           # hf: in-process generate; openai: a vLLM server (infra/vllm/serve.sh infer MODEL)
    max_new_tokens: 256   # a fast-mode answer is ~150-250 tokens with the tiny tokenizer
    temperature: 0.0      # greedy
    top_p: 1.0
    batch_size: 8         # hf: prompts per generate call
    concurrency: 8        # openai: requests in flight
    base_url: http://127.0.0.1:8000/v1  # openai only
    served_model: p3-policy  # openai only: the server's --served-model-name
    timeout_s: 300        # openai only: per request
  ego_mlp:
    hidden: 64            # hidden units of the 2-layer MLP
    epochs: 300           # full-batch Adam steps on the train split
    lr: 0.01
