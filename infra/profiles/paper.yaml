# Paper scale (Table "Experimental setup" of the paper): real data roots, Qwen2.5-VL-3B, 8 GPUs.
# Apply with:  dvc exp run $(autodrive-p3 profile infra/profiles/paper.yaml)
# Keys are added here as the stages that own them land; every key must exist in params.yaml.
common:
  seed: 0
