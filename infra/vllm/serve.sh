#!/usr/bin/env bash
# Serve a model folder with vLLM from the separate vLLM environment (infra/vllm/requirements.txt).
# Bound to 127.0.0.1 unless VLLM_HOST says otherwise; the project talks to it over HTTP only.
#
#   infra/vllm/serve.sh infer   models/grpo/p3        # OpenAI-compatible server for evaluation (policy/generate.py openai)
#   infra/vllm/serve.sh teacher /ckpt/Qwen2.5-VL-72B-Instruct   # the P3-CoT teacher (cot stage, teacher: openai)
#   infra/vllm/serve.sh rollout models/sft            # TRL server mode for GRPO rollouts (grpo.trainer.vllm_mode: server)
#   infra/vllm/serve.sh infer models:/autodrive-p3-nuscenes-fast@champion   # the registry's champion (docs/registry.md)
# A models:/<name>@<alias> or models:/<name>/<version> reference is resolved by the project's python (PROJECT_PY,
# default .venv/bin/python: autodrive_p3.registry, the store of params.yaml / MLFLOW_TRACKING_URI) to a local copy.
set -euo pipefail
mode=${1:?usage: serve.sh infer|teacher|rollout MODEL_DIR}
model=${2:?usage: serve.sh infer|teacher|rollout MODEL_DIR}
venv=${VLLM_VENV:-.venv-vllm}
if [[ "$model" == models:/* ]]; then
  model=$("${PROJECT_PY:-.venv/bin/python}" -m autodrive_p3.registry "$model")
fi
host=${VLLM_HOST:-127.0.0.1}
port=${VLLM_PORT:-8000}
# 6 nuScenes frames (one video of 432 visual tokens) or 4 stitched NAVSIM frames (288) per prompt.
mm='{"image": 0, "video": 1}'
case "$mode" in
  infer)
    exec "$venv/bin/vllm" serve "$model" --host "$host" --port "$port" --served-model-name p3-policy \
      --dtype bfloat16 --max-model-len 4096 --limit-mm-per-prompt "$mm" \
      --mm-processor-kwargs '{"min_pixels": 112896, "max_pixels": 112896, "fps": 2}' \
      --tensor-parallel-size "${TP:-1}" ;;
  teacher)
    # Qwen2.5-VL-72B-Instruct in bf16 needs ~150 GB of weights: TP=8 on 8x80 GB (or TP=4 with FP8).
    exec "$venv/bin/vllm" serve "$model" --host "$host" --port "$port" --served-model-name p3-teacher \
      --dtype bfloat16 --max-model-len 8192 --limit-mm-per-prompt '{"image": 1, "video": 0}' \
      --tensor-parallel-size "${TP:-8}" --max-num-seqs "${MAX_SEQS:-64}" ;;
  rollout)
    # TRL's weight-syncing server; the trainer pushes new weights to it every step (NCCL group on port+1).
    exec "$venv/bin/trl" vllm-serve --model "$model" --host "$host" --port "$port" \
      --tensor-parallel-size "${TP:-1}" --data-parallel-size "${DP:-1}" --dtype bfloat16 \
      --gpu-memory-utilization "${GPU_MEM:-0.9}" --max-model-len 4096 ;;
  *)
    echo "unknown mode $mode (infer|teacher|rollout)" >&2; exit 2 ;;
esac
