# Modes profile (P3-10): the paper's chain of thinking modes on the embedded default world and tiny model:
# SFT on the verified P3-CoT (detailed), P3-GRPO in detailed mode, both distilled students (distill@fast /
# distill@detailed) and the adaptive model, each evaluated in its modes with its speed
# (reports/evaluate/runtime.md). The default graph trains the fast chain only: the detailed SFT alone is several
# times the default make repro's 15-minute budget here (docs/thinking-modes.md). Run:
#     dvc exp run $(autodrive-p3 profile infra/profiles/modes.yaml)
# What one run measured: reports/modes/ and docs/thinking-modes.md. Every key must exist in params.yaml.
sft:
  mode: detailed          # grpo.mode auto follows models/sft/p3_mode.json
distill:
  modes: [fast, detailed] # the paper's two versions from the detailed P3-GRPO teacher
adaptive:
  train: true             # the adaptive mode, warm-started from the detailed SFT model
evaluate:
  # base left out: untrained, it writes to the detailed budget on every prompt (its row is the default graph's)
  models: [sft, grpo, distill/fast, distill/detailed, adaptive, constant_velocity, ego_mlp, gt]
