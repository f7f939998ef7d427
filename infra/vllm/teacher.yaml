# vLLM server for the P3-CoT teacher (params: cot.teacher: openai, cot.openai.*).
# Run from the separate vLLM environment (its pins conflict with the training stack), on an 8-GPU node:
#
#   export VLLM_API_KEY=...            # optional; then export the same value as $OPENAI_API_KEY for the stage
#   vllm serve --config infra/vllm/teacher.yaml
#   dvc exp run -S cot.teacher=openai -S cot.openai.base_url=http://127.0.0.1:8000/v1 cot
#
# Qwen2.5-VL-72B-Instruct in bf16 needs ~150 GB of weights: tensor parallel over 8 x 80 GB. Arguments are the long
# CLI names of `vllm serve`; the command line overrides them.
model: /models/Qwen2.5-VL-72B-Instruct       # local folder (no hub access at run time)
served-model-name: Qwen/Qwen2.5-VL-72B-Instruct   # = params cot.openai.model
host: 127.0.0.1                              # bind locally; put a proxy in front to expose it
port: 8000
tensor-parallel-size: 8
dtype: bfloat16
max-model-len: 8192                          # one final frame + the stage prompt + up to 1.5k generated tokens
limit-mm-per-prompt: '{"image": 1}'          # the paper's teacher prompts carry only the final frame
gpu-memory-utilization: 0.9
max-num-seqs: 64                             # >= cot.openai.concurrency
generation-config: vllm                      # use the request's sampling params, not the model folder's
