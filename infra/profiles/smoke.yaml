# Smoke profile: the demo's shape (val split, GRPO on both benchmarks with mid-run held-out reward) at the smallest
# sizes that still run every stage; for the slow-tier test of flows.reproduce (tests/flows/test_reproduce.py), not
# for results. Every key must exist in params.yaml.
world:
  nuscenes:
    scenes: 6
    keyframes: 14
    test_fraction: 0.34
  navsim:
    scenes: 5
    keyframes: 20
    test_fraction: 0.2
build_data:
  val_fraction: 0.34
sft:
  text_warmup:
    steps: 4
    batch_size: 4
    ego_motion_fraction: 0.5
  trainer:
    num_train_epochs: 1
    max_steps: 2
    save_steps: 1
grpo:
  sources: [nuscenes, navsim]
  max_train_samples: 1
  eval_samples: 1
  eval_split: val
  trainer:
    max_steps: 2
    eval_strategy: steps
    eval_steps: 1
    max_completion_length: 32
evaluate:
  max_samples: 3
distill:
  modes: []              # no distillation in the multi-seed study (P3-09: its 2-hour budget; the variants
                          #   without history or video have no full-prompt teacher)
adaptive:
  train: false            # the adaptive mode is not part of this study (its warm start and GRPO: docs/thinking-modes.md)
