# Outputs: cached (dvc checkout restores them), or `cache: false` + `persist: true` (kept in git; DVC does not
# delete them before a run and the stage replaces them atomically, last, so a failed run leaves the last good
# ones). Never `cache: false` alone: a failed run would lose the file (docs/reliability.md).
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
          persist: true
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
          persist: true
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
          persist: true
      - reports/dataset_report/nuscenes.png:
          cache: false
          persist: true
      - reports/dataset_report/navsim.png:
          cache: false
          persist: true
      - reports/dataset_report/nuscenes.json:
          cache: false
          persist: true
      - reports/dataset_report/navsim.json:
          cache: false
          persist: true
    metrics:
      - reports/dataset_report/metrics.json:
          cache: false
          persist: true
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
          persist: true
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
      - ${common.reports_dir}/sft/curve.csv:  # drawn by report as an image plot (no vega from a CDN)
          cache: false
          persist: true
    metrics:
      - ${common.reports_dir}/sft/metrics.json:
          cache: false
          persist: true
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
      - ${common.models_dir}/adaptive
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
      - ${common.reports_dir}/evaluate/all_metrics.json  # every sub-metric; the headline is the DVC metric
    metrics:  # per-model folders reports/evaluate/<model>/<benchmark>/ are rewritten on every run; timings.json
      - ${common.reports_dir}/evaluate/metrics.json:  # (wall clock) is not tracked, so reruns leave dvc.lock
          cache: false
          persist: true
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
      - ${common.models_dir}/adaptive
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
      - ${common.reports_dir}/register/decision.json
    metrics:
      - ${common.reports_dir}/register/metrics.json:
          cache: false
          persist: true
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
      - ${common.reports_dir}/sft/curve.csv
      - ${common.reports_dir}/register/decision.json
    params:
      - evaluate.modes
      - grpo.variant
    outs:
      - ${common.reports_dir}/paper/README.md
    metrics:
      - ${common.reports_dir}/paper/metrics.json:
          cache: false
          persist: true
    plots:  # the only plots, images: `dvc plots show` renders them offline (a CSV plot loads vega from a CDN)
      - ${common.reports_dir}/paper/figures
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
          persist: true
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
          persist: true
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
      - ${common.reports_dir}/grpo/${grpo.variant}/curve.csv  # drawn by report as image plots (KL, each reward)
    metrics:
      - ${common.reports_dir}/grpo/${grpo.variant}/metrics.json:
          cache: false
          persist: true
  closed_loop:  # beyond the paper: the policies drive the reactive synthetic world (docs/closed-loop.md)
    cmd: python -m stages.closed_loop
    deps:
      - stages/closed_loop.py
      - src/autodrive_p3/answer.py
      - src/autodrive_p3/atomic.py
      - src/autodrive_p3/boxes.py
      - src/autodrive_p3/config.py
      - src/autodrive_p3/data/common.py
      - src/autodrive_p3/data/images.py
      - src/autodrive_p3/data/keyobjects.py
      - src/autodrive_p3/data/navsim.py
      - src/autodrive_p3/data/occupancy.py
      - src/autodrive_p3/data/prompts.py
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
      - src/autodrive_p3/world
      - ${common.models_dir}/grpo/${grpo.variant}
      - ${common.data_dir}/p3/navsim/samples.parquet
    params:
      - common.seed
      - world.navsim
      - world.supersample
      - world.jpeg_quality
      - build_data.jpeg_quality
      - build_data.command.stop_distance_m
      - evaluate.modes
      - evaluate.generation
      - evaluate.ego_mlp
      - closed_loop
    outs:  # cached: dvc checkout restores them after a failed run (P3-13)
      - ${common.reports_dir}/closed_loop/gifs
      - ${common.reports_dir}/closed_loop/all_metrics.json  # every aggregate; the headline is the DVC metric
      - ${common.reports_dir}/closed_loop/episodes.json
      - ${common.reports_dir}/closed_loop/closed_loop.md:  # git-tracked, replaced only when the stage succeeds
          cache: false
          persist: true
    metrics:  # timings.json (wall clock) is written beside it, untracked, so reruns leave dvc.lock unchanged
      - ${common.reports_dir}/closed_loop/metrics.json:
          cache: false
          persist: true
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
        - ${common.reports_dir}/distill/${item}/curve.csv:  # the student's loss (an output: every plot is an image)
            cache: false
            persist: true
      metrics:
        - ${common.reports_dir}/distill/${item}/metrics.json:
            cache: false
            persist: true
  adaptive:  # beyond the paper: the model decides per scene whether to reason (docs/thinking-modes.md "Adaptive mode")
    cmd: python -m stages.adaptive
    deps:
      - stages/adaptive.py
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
      - src/autodrive_p3/policy
      - src/autodrive_p3/rewards
      - src/autodrive_p3/tracking.py
      - src/autodrive_p3/training/adaptive.py
      - src/autodrive_p3/training/grpo.py
      - src/autodrive_p3/training/publish.py
      - src/autodrive_p3/training/resume.py
      - src/autodrive_p3/training/settings.py
      - src/autodrive_p3/training/sft.py
      - src/autodrive_p3/types.py
      - ${common.models_dir}/sft
      - ${common.data_dir}/p3/nuscenes/cot.parquet  # the prompts and both targets (an adaptive answer may reason)
      - ${common.data_dir}/p3/navsim/cot.parquet  # adaptive.sources may add NAVSIM
    params:
      - common.seed
      - adaptive
      - rewards
      - evaluate.navsim_cases
    outs:
      - ${common.models_dir}/adaptive
      - ${common.models_dir}/adaptive-checkpoints:
          persist: true
          cache: false
      - ${common.reports_dir}/adaptive/curve.csv:  # the warm start's loss and the GRPO curves (think fraction)
          cache: false
          persist: true
    metrics:
      - ${common.reports_dir}/adaptive/metrics.json:
          cache: false
          persist: true
