# Embedded default: one CPU process, no DeepSpeed (what `python -m stages.sft` does without accelerate).
compute_environment: LOCAL_MACHINE
debug: false
distributed_type: 'NO'
machine_rank: 0
main_training_function: main
mixed_precision: 'no'
num_machines: 1
num_processes: 1
use_cpu: true
