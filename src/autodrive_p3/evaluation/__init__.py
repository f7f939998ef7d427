"""Evaluation: policies (model backends and the paper's baselines) answer the test split; answers are scored."""
