# Demo profile (P3-09): the embedded world and tiny model, sized so that the method's effect can be measured on a
# CPU over seeds. Held-out splits of >= 200 test samples per benchmark plus a validation split (every recipe or
# checkpoint choice is made there, never on test). Run over seeds with the ablations:
#     python -m flows.reproduce --seeds 0 1 2          (reports/reproduction/, README "Results")
# or once:  dvc exp run $(autodrive-p3 profile infra/profiles/demo.yaml)
# How each value was chosen, with what was measured: docs/demo.md. Every key must exist in params.yaml.
world:
  workers: 2                # both cores build scenes (output identical for any value)
  nuscenes:
    scenes: 64              # x 40 key frames: 28 samples per scene
    keyframes: 40
    test_fraction: 0.125    # 8 test scenes: 224 test samples
  navsim:
    scenes: 48              # x 40 frames: 24 samples per log
    keyframes: 40
    test_fraction: 0.1875   # 9 test logs: 216 test samples
build_data:
  workers: 2
  val_fraction: 0.1         # of the train scenes / logs: ~6 nuScenes scenes and ~4 NAVSIM logs for validation
sft:
  history_dropout: 0.05     # a twentieth of the train samples without their history: the no_history ablation's prompt
                            #   (it shares this SFT; without any its answers did not parse; 0.1 cost NAVSIM: docs/demo.md)
  text_warmup:
    steps: 1500
    batch_size: 16
    ego_motion_fraction: 0.5  # half of each warm-up batch is fresh synthetic ego motion (docs/demo.md)
  trainer:
    num_train_epochs: 1
    per_device_train_batch_size: 4
    save_steps: 100
grpo:
  sources: [nuscenes, navsim]  # the reward's L2 (nuScenes) and PDMS (NAVSIM) terms both train
  max_train_samples: 64     # per source
  eval_samples: 4           # per source, from the validation split (held-out reward before, at 6, 12 and after)
  eval_split: val
  trainer:
    max_steps: 12
    per_device_train_batch_size: 32  # 4 prompts x group 8 per step
    eval_strategy: steps
    eval_steps: 6
    save_steps: 6
    learning_rate: 1.0e-4
evaluate:
  models: [sft, grpo, constant_velocity, ego_mlp, gt]
distill:
  modes: []              # no distillation in the multi-seed study (P3-09: its 2-hour budget; the variants
                          #   without history or video have no full-prompt teacher)
adaptive:
  train: false            # the adaptive mode is not part of this study (its warm start and GRPO: docs/thinking-modes.md)
