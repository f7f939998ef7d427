"""Training: build TRL trainers (SFT, GRPO, distillation) from typed configs."""
