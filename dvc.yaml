stages:
  world:
    cmd: python -m stages.world
    deps:
      - stages/world.py
      - src/autodrive_p3/boxes.py
      - src/autodrive_p3/config.py
      - src/autodrive_p3/frames.py
      - src/autodrive_p3/progress.py
      - src/autodrive_p3/tracking.py
      - src/autodrive_p3/types.py
      - src/autodrive_p3/world
    params:
      - common.seed
      - world
    outs:
      - ${common.data_dir}/world/nuscenes
      - ${common.data_dir}/world/navsim
    metrics:
      - reports/world/metrics.json:
          cache: false
  build_data:
    cmd: python -m stages.build_data
    deps:
      - stages/build_data.py
      - src/autodrive_p3/boxes.py
      - src/autodrive_p3/atomic.py
      - src/autodrive_p3/config.py
      - src/autodrive_p3/data
      - src/autodrive_p3/frames.py
      - src/autodrive_p3/progress.py
      - src/autodrive_p3/tracking.py
      - src/autodrive_p3/types.py
      - ${common.data_dir}/${build_data.nuscenes_root}
      - ${common.data_dir}/${build_data.navsim_root}
    params:
      - common.data_dir
      - common.seed
      - build_data
    outs:
      - ${common.data_dir}/p3/nuscenes/samples.parquet
      - ${common.data_dir}/p3/nuscenes/occupancy.parquet
      - ${common.data_dir}/p3/nuscenes/frames
      - ${common.data_dir}/p3/navsim/samples.parquet
      - ${common.data_dir}/p3/navsim/frames
    metrics:
      - reports/build_data/metrics.json:
          cache: false
  dataset_report:
    cmd: python -m stages.dataset_report
    deps:
      - stages/dataset_report.py
      - src/autodrive_p3/atomic.py
      - src/autodrive_p3/config.py
      - src/autodrive_p3/data/report.py
      - src/autodrive_p3/data/store.py
      - src/autodrive_p3/tracking.py
      - src/autodrive_p3/types.py
      - ${common.data_dir}/p3/nuscenes/samples.parquet
      - ${common.data_dir}/p3/navsim/samples.parquet
    params:
      - common.data_dir
      - build_data.nuscenes_version
      - dataset_report
    outs:
      - reports/dataset_report/dataset_report.md:
          cache: false
      - reports/dataset_report/nuscenes.png:
          cache: false
      - reports/dataset_report/navsim.png:
          cache: false
      - reports/dataset_report/nuscenes.json:
          cache: false
      - reports/dataset_report/navsim.json:
          cache: false
    metrics:
      - reports/dataset_report/metrics.json:
          cache: false
  base_model:
    cmd: python -m stages.base_model
    deps:
      - stages/base_model.py
      - src/autodrive_p3/answer.py
      - src/autodrive_p3/atomic.py
      - src/autodrive_p3/config.py
      - src/autodrive_p3/data/prompts.py
      - src/autodrive_p3/data/sources.py
      - src/autodrive_p3/data/store.py
      - src/autodrive_p3/policy/model.py
      - src/autodrive_p3/policy/tiny.py
      - src/autodrive_p3/tracking.py
      - src/autodrive_p3/types.py
      - ${common.data_dir}/p3/nuscenes/samples.parquet
      - ${common.data_dir}/p3/navsim/samples.parquet
    params:
      - common.seed
      - model
      - sft.sources
    outs:
      - ${common.models_dir}/base
    metrics:
      - ${common.reports_dir}/base_model/metrics.json:
          cache: false
  sft:
    cmd: python -m autodrive_p3.launch stages.sft  # one process, or accelerate launch (params launch:)
    deps:
      - stages/sft.py
      - src/autodrive_p3/launch.py
      - src/autodrive_p3/answer.py
      - src/autodrive_p3/atomic.py
      - src/autodrive_p3/config.py
      - src/autodrive_p3/training/sft.py
      - src/autodrive_p3/training/resume.py
      - src/autodrive_p3/training/publish.py
      - src/autodrive_p3/training/settings.py
      - src/autodrive_p3/data/prompts.py
      - src/autodrive_p3/data/sources.py
      - src/autodrive_p3/data/ego_motion.py
      - src/autodrive_p3/data/keyobjects.py
      - src/autodrive_p3/data/store.py
      - src/autodrive_p3/frames.py
      - src/autodrive_p3/policy/model.py
      - src/autodrive_p3/policy/trained_mode.py
      - src/autodrive_p3/tracking.py
      - src/autodrive_p3/types.py
      - ${common.models_dir}/base
      - ${common.data_dir}/p3/nuscenes/samples.parquet
      - ${common.data_dir}/p3/navsim/samples.parquet
      - ${common.data_dir}/p3/nuscenes/cot.parquet
      - ${common.data_dir}/p3/navsim/cot.parquet
    params:
      - common.seed
      - sft
      - launch.num_processes  # the global batch: processes x per-device batch
      - launch.config
      - build_data.command
    outs:
      - ${common.models_dir}/sft
      - ${common.models_dir}/sft-checkpoints:
          persist: true
          cache: false
    metrics:
      - ${common.reports_dir}/sft/metrics.json:
          cache: false
    plots:
      - ${common.reports_dir}/sft/curve.csv:
          x: step
          y: loss
          cache: false
  evaluate:
    cmd: python -m stages.evaluate
    deps:
      - stages/evaluate.py
      - src/autodrive_p3/answer.py
      - src/autodrive_p3/atomic.py
      - src/autodrive_p3/boxes.py
      - src/autodrive_p3/config.py
      - src/autodrive_p3/data/occupancy.py
      - src/autodrive_p3/data/prompts.py
      - src/autodrive_p3/data/sources.py
      - src/autodrive_p3/data/store.py
      - src/autodrive_p3/evaluation
      - src/autodrive_p3/frames.py
      - src/autodrive_p3/metrics
      - src/autodrive_p3/openai_client.py
      - src/autodrive_p3/policy
      - src/autodrive_p3/progress.py
      - src/autodrive_p3/registry.py
      - src/autodrive_p3/rewards
      - src/autodrive_p3/tracking.py
      - src/autodrive_p3/types.py
      - ${common.models_dir}/base
      - ${common.models_dir}/sft
      - ${common.models_dir}/grpo/${grpo.variant}
      - ${common.models_dir}/distill/fast
      - ${common.models_dir}/distill/detailed
      - ${common.data_dir}/p3/nuscenes/samples.parquet
      - ${common.data_dir}/p3/nuscenes/occupancy.parquet
      - ${common.data_dir}/p3/navsim/samples.parquet
      - ${common.data_dir}/p3/nuscenes/cot.parquet  # detailed-mode budgets (evaluate.modes)
      - ${common.data_dir}/p3/navsim/cot.parquet
      - ${common.data_dir}/${evaluate.navsim_cases}
    params:
      - common.seed
      - sft.mode  # the chain's mode when no scored folder records one
      - evaluate
    outs:  # every model's answers and per-sample scores (<model>/<benchmark>.parquet), cached: `dvc checkout` restores them
      - ${common.reports_dir}/evaluate/predictions
      - ${common.reports_dir}/evaluate/all_metrics.json:  # every sub-metric; the headline is the DVC metric
          cache: false
    metrics:  # per-model folders reports/evaluate/<model>/<benchmark>/ are rewritten on every run; timings.json
      - ${common.reports_dir}/evaluate/metrics.json:  # (wall clock) is not tracked, so reruns leave dvc.lock
          cache: false
  register:  # every evaluated model folder -> a registry version per benchmark; gates move @champion (docs/registry.md)
    cmd: python -m stages.register
    deps:
      - stages/register.py
      - src/autodrive_p3/answer.py
      - src/autodrive_p3/atomic.py
      - src/autodrive_p3/boxes.py
      - src/autodrive_p3/config.py
      - src/autodrive_p3/data/occupancy.py
      - src/autodrive_p3/data/prompts.py
      - src/autodrive_p3/data/sources.py
      - src/autodrive_p3/data/store.py
      - src/autodrive_p3/evaluation/baselines.py
      - src/autodrive_p3/evaluation/promotion.py
      - src/autodrive_p3/evaluation/run.py
      - src/autodrive_p3/evaluation/reproduction.py
      - src/autodrive_p3/evaluation/scoring.py
      - src/autodrive_p3/frames.py
      - src/autodrive_p3/metrics
      - src/autodrive_p3/openai_client.py
      - src/autodrive_p3/policy
      - src/autodrive_p3/progress.py
      - src/autodrive_p3/registry.py
      - src/autodrive_p3/rewards
      - src/autodrive_p3/tracking.py
      - src/autodrive_p3/types.py
      - ${common.reports_dir}/evaluate/metrics.json
      - ${common.models_dir}/sft
      - ${common.models_dir}/grpo/${grpo.variant}
      - ${common.models_dir}/distill/fast
      - ${common.models_dir}/distill/detailed
      - ${common.data_dir}/p3/nuscenes/samples.parquet
      - ${common.data_dir}/p3/nuscenes/occupancy.parquet
      - ${common.data_dir}/p3/navsim/samples.parquet
    params:
      - common.seed
      - tracking
      - evaluate.models
      - evaluate.benchmarks
      - evaluate.modes
      - register
    outs:
      - ${common.reports_dir}/register/decision.json:
          cache: false
    metrics:
      - ${common.reports_dir}/register/metrics.json:
          cache: false
  report:  # the paper's tables and figures from this run's outputs, paper figures beside (docs/report.md)
    cmd: python -m stages.report
    deps:
      - stages/report.py
      - src/autodrive_p3/atomic.py
      - src/autodrive_p3/config.py
      - src/autodrive_p3/evaluation/paper_report.py
      - src/autodrive_p3/tracking.py
      - src/autodrive_p3/types.py
      - ${common.reports_dir}/evaluate/all_metrics.json
      - ${common.reports_dir}/grpo/${grpo.variant}/metrics.json
      - ${common.reports_dir}/grpo/${grpo.variant}/curve.csv
      - ${common.reports_dir}/register/decision.json
    params:
      - evaluate.modes
      - grpo.variant
    outs:
      - ${common.reports_dir}/paper/README.md:
          cache: false
    metrics:
      - ${common.reports_dir}/paper/metrics.json:
          cache: false
    plots:  # image plots: `dvc plots show` renders them offline (no vega from a CDN)
      - ${common.reports_dir}/paper/figures:
          cache: false
  cot:
    cmd: python -m stages.cot
    deps:
      - stages/cot.py
      - src/autodrive_p3/answer.py
      - src/autodrive_p3/atomic.py
      - src/autodrive_p3/boxes.py
      - src/autodrive_p3/config.py
      - src/autodrive_p3/data/cot
      - src/autodrive_p3/data/store.py
      - src/autodrive_p3/openai_client.py
      - src/autodrive_p3/tracking.py
      - src/autodrive_p3/types.py
      - ${common.data_dir}/p3/nuscenes/samples.parquet
      - ${common.data_dir}/p3/nuscenes/frames
      - ${common.data_dir}/p3/navsim/samples.parquet
      - ${common.data_dir}/p3/navsim/frames
    params:
      - common.data_dir
      - cot
    outs:
      - reports/cot/report.json:
          cache: false
      - ${common.data_dir}/p3/nuscenes/cot.parquet
      - ${common.data_dir}/p3/nuscenes/cot_fast.parquet
      - ${common.data_dir}/p3/navsim/cot.parquet
      - ${common.data_dir}/p3/navsim/cot_fast.parquet
      - ${common.data_dir}/p3/nuscenes/cot_cache:
          persist: true
          cache: false
      - ${common.data_dir}/p3/navsim/cot_cache:
          persist: true
          cache: false
    metrics:
      - reports/cot/metrics.json:
          cache: false
  grpo:  # the default variant (grpo.variant, P3-GRPO); the ablations are on demand in ablations/dvc.yaml
    cmd: python -m autodrive_p3.launch stages.grpo  # one process, or accelerate launch (params launch:)
    deps:
      - stages/grpo.py
      - src/autodrive_p3/launch.py
      - src/autodrive_p3/answer.py
      - src/autodrive_p3/atomic.py
      - src/autodrive_p3/boxes.py
      - src/autodrive_p3/config.py
      - src/autodrive_p3/data/ego_motion.py
      - src/autodrive_p3/data/keyobjects.py
      - src/autodrive_p3/training/grpo.py
      - src/autodrive_p3/training/resume.py
      - src/autodrive_p3/training/publish.py
      - src/autodrive_p3/training/settings.py
      - src/autodrive_p3/rewards
      - src/autodrive_p3/policy
      - src/autodrive_p3/data/prompts.py
      - src/autodrive_p3/data/sources.py
      - src/autodrive_p3/data/store.py
      - src/autodrive_p3/frames.py
      - src/autodrive_p3/metrics
      - src/autodrive_p3/tracking.py
      - src/autodrive_p3/training/sft.py
      - src/autodrive_p3/types.py
      - ${common.models_dir}/sft
      - ${common.data_dir}/p3/nuscenes/samples.parquet
      - ${common.data_dir}/p3/nuscenes/cot.parquet
      - ${common.data_dir}/p3/navsim/samples.parquet  # grpo.sources may add NAVSIM
      - ${common.data_dir}/p3/navsim/cot.parquet
    params:
      - common.seed
      - sft.mode  # grpo.mode auto on a folder without p3_mode.json
      - rewards
      - evaluate.navsim_cases
      - grpo
      - launch.num_processes  # the global batch: processes x per-device batch
      - launch.config
    outs:
      - ${common.models_dir}/grpo/${grpo.variant}
      - ${common.models_dir}/grpo-checkpoints/${grpo.variant}:
          persist: true
          cache: false
    metrics:
      - ${common.reports_dir}/grpo/${grpo.variant}/metrics.json:
          cache: false
    plots:
      - ${common.reports_dir}/grpo/${grpo.variant}/curve.csv:
          x: step
          y: reward/total
  distill:  # rejection-sampling distillation of the P3-GRPO model: distill@fast, distill@detailed (docs/thinking-modes.md)
    foreach: [fast, detailed]
    do:
      cmd: python -m stages.distill ${item}
      deps:
        - stages/distill.py
        - src/autodrive_p3/answer.py
        - src/autodrive_p3/atomic.py
        - src/autodrive_p3/boxes.py
        - src/autodrive_p3/config.py
        - src/autodrive_p3/data/ego_motion.py
        - src/autodrive_p3/data/keyobjects.py
        - src/autodrive_p3/data/prompts.py
        - src/autodrive_p3/data/sources.py
        - src/autodrive_p3/data/store.py
        - src/autodrive_p3/frames.py
        - src/autodrive_p3/metrics
        - src/autodrive_p3/openai_client.py
        - src/autodrive_p3/policy
        - src/autodrive_p3/rewards
        - src/autodrive_p3/tracking.py
        - src/autodrive_p3/training/distill.py
        - src/autodrive_p3/training/publish.py
        - src/autodrive_p3/training/resume.py
        - src/autodrive_p3/training/settings.py
        - src/autodrive_p3/training/sft.py
        - src/autodrive_p3/types.py
        - ${common.models_dir}/grpo/${grpo.variant}
        - ${common.data_dir}/p3/nuscenes/samples.parquet
        - ${common.data_dir}/p3/nuscenes/cot.parquet  # a detailed teacher's prompts and budget
        - ${common.data_dir}/p3/navsim/samples.parquet  # distill.sources may add NAVSIM
        - ${common.data_dir}/p3/navsim/cot.parquet
      params:
        - common.seed
        - distill
        - rewards
        - grpo.variant
        - evaluate.navsim_cases
      outs:
        - ${common.models_dir}/distill/${item}
        - ${common.models_dir}/distill-checkpoints/${item}:
            persist: true
            cache: false
      metrics:
        - ${common.reports_dir}/distill/${item}/metrics.json:
            cache: false
      plots:
        - ${common.reports_dir}/distill/${item}/curve.csv:
            x: step
            y: loss
            cache: false
