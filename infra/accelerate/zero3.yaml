# Paper scale: one node, 8 GPUs, DeepSpeed ZeRO-3 (settings in infra/deepspeed/zero3.json; "auto" values are
# filled from the trainer config). Run: accelerate launch --config_file infra/accelerate/zero3.yaml -m stages.sft
compute_environment: LOCAL_MACHINE
debug: false
distributed_type: DEEPSPEED
deepspeed_config:
  deepspeed_config_file: infra/deepspeed/zero3.json
  deepspeed_multinode_launcher: standard
  zero3_init_flag: true
machine_rank: 0
main_training_function: main
num_machines: 1
num_processes: 8
rdzv_backend: static
same_network: true
use_cpu: false
