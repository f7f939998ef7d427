#!/usr/bin/env bash
# P3-10 GPU check: generation speed per thinking mode at Qwen2.5-VL-3B's sizes (random weights, bf16, SDPA, batch 1
# and 8) and a few bf16 SFT / P3-GRPO steps of the tiny model; prints one summary table (benchmarks/gpu_check.py).
#
# Needs python with torch + transformers (>= 5.17); nothing from the network. The project is imported from src/.
# TRL for the training rows: if it is not installed, put its wheel (and any other missing pure-python wheels:
# accelerate, datasets, ...) in a folder and pass it as GPU_CHECK_WHEELS; they are installed with --no-deps into a
# temporary folder, never into the machine's environment. Without TRL the training rows say "skipped".
#
# Usage: bash benchmarks/gpu_check.sh [--repeats N] [--json out.json]      (CUDA; bounded at 8 min)
#        bash benchmarks/gpu_check.sh --cpu-smoke                          (the same code on CPU, toy sizes)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 HF_DATASETS_OFFLINE=1 TOKENIZERS_PARALLELISM=false
export MLFLOW_ENABLE_TELEMETRY=false DO_NOT_TRACK=1
SITE=$(mktemp -d)
trap 'rm -rf "$SITE"' EXIT
if [[ -n "${GPU_CHECK_WHEELS:-}" ]]; then
  shopt -s nullglob
  wheels=("$GPU_CHECK_WHEELS"/*.whl)
  if (( ${#wheels[@]} )); then
    "$PY" -m pip install -q --no-index --no-deps --target "$SITE" "${wheels[@]}"
  else
    echo "gpu_check.sh: GPU_CHECK_WHEELS=$GPU_CHECK_WHEELS holds no .whl files" >&2
  fi
fi
export PYTHONPATH="$PWD/src:$SITE${PYTHONPATH:+:$PYTHONPATH}"
exec timeout "${GPU_CHECK_TIMEOUT_S:-480}" "$PY" benchmarks/gpu_check.py "$@"
