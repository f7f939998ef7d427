# Paper scale (Table "Experimental setup" of the paper): real data roots, Qwen2.5-VL-3B, 8 GPUs.
# Apply with:  dvc exp run $(autodrive-p3 profile infra/profiles/paper.yaml)
# Keys are added here as the stages that own them land; every key must exist in params.yaml.
common:
  seed: 0
build_data:                # real datasets, symlinked into the repo (DVC deps must live inside it; README "Real data")
  nuscenes_root: real/nuscenes  # -> data/real/nuscenes: the full nuScenes dataroot (+ can_bus/ expansion)
  navsim_root: real/navsim      # -> data/real/navsim: navsim_logs/ + sensor_blobs/ (OpenScene layout)
  nuscenes_version: v1.0-trainval
  navsim_splits:
    train: trainval
    test: test
evaluate:
  models: [base, sft, grpo, distill/fast, distill/detailed, adaptive, constant_velocity, ego_mlp, gt]
  modes: [fast, detailed, adaptive]  # adaptive: models/adaptive (the adaptive stage), scored in its own mode only
  navsim_cases: real/navsim/metric_cases  # p3-metric-case/1 JSONL made from the navsim metric cache (metrics/navsim_adapter.py)
model:
  base: /models/Qwen2.5-VL-3B-Instruct  # a LOCAL folder (checked by base_model, linked into models/base); edit the path
sft:
  sources: [nuscenes]     # one model per benchmark (paper); run again with [navsim] and num_train_epochs 2
  mode: detailed          # the paper's chain: SFT on the P3-CoT, P3-GRPO in detailed mode, then distill@fast / @detailed
  text_warmup:
    steps: 0              # Qwen2.5-VL-3B-Instruct already writes JSON; the warm-up is for the random tiny model
  trainer:                # paper Table "hyperparameters", cold start: AdamW, lr 2e-5, batch 8, 1 epoch nuScenes
    learning_rate: 2.0e-5
    per_device_train_batch_size: 1  # x 8 GPUs (infra/accelerate/zero2.yaml) = batch 8
    num_train_epochs: 1
    bf16: true
    activation_checkpointing: true
    dataloader_pin_memory: true
    dataloader_num_workers: 4
    save_steps: 500
grpo:
  sources: [nuscenes]     # one model per benchmark (paper); NAVSIM: [navsim] (adds the PDMS term) and 10 epochs
  max_train_samples: 0
  eval_samples: 64
  pdms_workers: 16        # NAVSIM: a group of 8 x 4 prompts per GPU step scored in parallel
  trainer:                # paper Table "Experimental setup", P3-GRPO: AdamW, lr 1e-6, group 8, KL 0.01, batch 256
    learning_rate: 1.0e-6
    beta: 0.01
    num_generations: 8
    temperature: 1.0      # rollout sampling temperature (the authors' release)
    per_device_train_batch_size: 8  # 1 prompt x group 8 per GPU
    gradient_accumulation_steps: 4  # x 8 GPUs = 256 completions (32 prompts x 8) per optimizer step
    num_train_epochs: 5   # nuScenes 5, NAVSIM 10
    max_steps: -1
    max_completion_length: 2048  # the detailed P3-CoT (sft.mode detailed); fast mode: 1024
    bf16: true
    activation_checkpointing: true
    dataloader_pin_memory: true
    save_steps: 50
    use_vllm: false       # video prompts: HF rollouts (TRL's vLLM client carries images only, docs/grpo.md)
register:
  skip: [base]             # the adaptive model is registered too (the default skips it: a few-step measurement)
  baseline_gate: required  # a Qwen2.5-VL-3B candidate must beat constant velocity and the ego MLP to be promoted
distill:                  # the paper's two versions from the P3-GRPO model (needs sft.mode: detailed for the detailed one)
  modes: [fast, detailed]
  max_train_samples: 0
  trainer:
    learning_rate: 2.0e-5 # as the cold-start SFT
    per_device_train_batch_size: 1
    num_train_epochs: 1
    bf16: true
    activation_checkpointing: true
    dataloader_pin_memory: true
    save_steps: 500
launch:                   # 8 GPUs per node, DeepSpeed ZeRO-2 (ZeRO-3: infra/accelerate/zero3.yaml); nodes, rank and the
  num_processes: 8        #   rendezvous address come from the job (P3_NUM_MACHINES, P3_MACHINE_RANK, ...; docs/multi-node.md)
  config: infra/accelerate/zero2.yaml
adaptive:                 # beyond the paper: the adaptive mode from the detailed chain's SFT model (docs/thinking-modes.md)
  train: true             # the default leaves it off (the tiny model never reasons); the paper scale trains it
  max_train_samples: 0
  sft:
    learning_rate: 2.0e-5 # as the cold-start SFT
    per_device_train_batch_size: 1
    num_train_epochs: 1
    bf16: true
    activation_checkpointing: true
    dataloader_pin_memory: true
    save_steps: 500
  grpo:                   # as grpo.trainer at paper scale, group 8 so both choices occur in a group
    learning_rate: 1.0e-6
    num_generations: 8
    temperature: 1.0
    per_device_train_batch_size: 8
    gradient_accumulation_steps: 4
    num_train_epochs: 1
    max_steps: -1
    max_completion_length: 2048  # the detailed budget: an adaptive answer may reason
    bf16: true
    activation_checkpointing: true
    dataloader_pin_memory: true
    save_steps: 50
