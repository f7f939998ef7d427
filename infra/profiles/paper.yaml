# Paper scale (Table "Experimental setup" of the paper): real data roots, Qwen2.5-VL-3B, 8 GPUs.
# Apply with:  dvc exp run $(autodrive-p3 profile infra/profiles/paper.yaml)
# Keys are added here as the stages that own them land; every key must exist in params.yaml.
common:
  seed: 0
model:
  base: /models/Qwen2.5-VL-3B-Instruct  # a LOCAL folder (checked by base_model, linked into models/base); edit the path
sft:
  sources: [nuscenes]     # one model per benchmark (paper); run again with [navsim] and num_train_epochs 2
  trainer:                # paper Table "hyperparameters", cold start: AdamW, lr 2e-5, batch 8, 1 epoch nuScenes
    learning_rate: 2.0e-5
    per_device_train_batch_size: 1  # x 8 GPUs (infra/accelerate/zero2.yaml) = batch 8
    num_train_epochs: 1
    bf16: true
    activation_checkpointing: true
    dataloader_pin_memory: true
    dataloader_num_workers: 4
    save_steps: 500
