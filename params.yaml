# AutoDrive-P3 pipeline parameters: the only source of hyperparameters and paths.
# The shipped values are the *embedded default* (a synthetic world and a tiny Qwen2.5-VL, minutes on 2 CPU cores).
# Paper scale: `dvc exp run $(autodrive-p3 profile infra/profiles/paper.yaml)` (see README).
# Override one value: `dvc exp run -S section.key=value`. Every key is checked by src/autodrive_p3/config.py.

common:
  seed: 0               # one seed for world generation, data splits, model init and training
  data_dir: data        # DVC outputs: synthetic world (data/world) and P3 samples (data/p3)
  models_dir: models    # DVC outputs: model folders
  reports_dir: reports  # DVC metrics, plots and paper-style tables

tracking:
  uri: sqlite:///mlruns/mlflow.db  # relative to the repo root; MLFLOW_TRACKING_URI overrides
  experiment: autodrive-p3
  registered_model: autodrive-p3   # model registry name used by checkpoint promotion

rewards:               # P3-GRPO rewards (src/autodrive_p3/rewards); the evaluation reuses the same scores
  weights:             # paper: format:perception:prediction:planning = 1:2:2:5
    format: 1.0
    perception: 2.0
    prediction: 2.0
    planning: 5.0
    pdms: 5.0          # NAVSIM only: PDM score added to the planning term (AutoVLA), same weight as planning
  l2_max: 5.0          # m; planning reward 2/(1+exp(clip(L2, 0, l2_max))); floor 0.013 at 5 m (paper gives no value)
  iou_threshold: 0.5   # Hungarian-matched box pairs count as true positives at IoU >= this
  format_gate: true    # format reward 0 zeroes every other reward (as in the authors' release)
  pdms_version: v1     # v1 (PDMS, navsim v1.1) or v2 (EPDMS) for the NAVSIM planning term

world:
  scale: default          # default: the sizes below; paper: 850 nuScenes scenes x 40 key frames, 1382 NAVSIM logs x 97
  version: v1.0-p3synth   # nuScenes version folder under data/world/nuscenes
  supersample: 1          # anti-aliasing: render at N x resolution and downscale (1 = off)
  jpeg_quality: 90
  workers: 1              # processes building scenes in parallel (output is identical for any value)
  nuscenes:
    scenes: 16            # devkit train / val scene names (val = test split); 8 -> 16 scenes: SFT parses 2/16 -> 32/32
    keyframes: 20         # 2 Hz key frames per scene (real nuScenes: ~40)
    width: 448            # CAM_FRONT size; intrinsics keep the real camera's field of view
    height: 252
    lanes_min: 1          # lanes per direction
    lanes_max: 2
    speed_limit: [8.0, 14.0]  # m/s
    traffic_density: 1.5  # moving vehicles per 100 m of lane
    parked_density: 3.0   # parked cars per 100 m of shoulder
    pedestrian_density: 2.5  # pedestrians per 100 m of sidewalk
    cyclist_rate: 0.2     # probability of a cyclist / motorcyclist ahead in the ego lane
    command_mix: {left: 0.07, right: 0.08, stop: 0.27, straight: 0.58}  # ego intention per scene, tuned so frame commands land near the appendix
    test_fraction: 0.25   # share of scenes in the devkit val split
  navsim:
    scenes: 12            # logs; a frame with 3 s history + 5 s future is a scene token (metric case); 8 -> 12: more SFT data
    keyframes: 20         # 2 Hz frames per log
    width: 480            # per camera: 1/4 of nuPlan's 1920x1080 (crop fractions stay the real ones)
    height: 270
    lanes_min: 2
    lanes_max: 3
    speed_limit: [10.0, 15.0]
    traffic_density: 4.5
    parked_density: 5.0
    pedestrian_density: 3.0
    cyclist_rate: 0.5
    command_mix: {left: 0.4, right: 0.24, stop: 0.06, straight: 0.3}  # tuned like nuScenes' (NAVSIM appendix)
    test_fraction: 0.25   # share of logs under navsim_logs/test (the rest: trainval)

build_data:
  nuscenes_root: world/nuscenes   # nuScenes dataroot under common.data_dir (the world's; real data: a symlink, see README)
  navsim_root: world/navsim       # navsim_logs/ + sensor_blobs/ under common.data_dir (the world's; real data: a symlink)
  nuscenes_version: v1.0-p3synth  # version folder under the nuScenes root (real data: v1.0-trainval)
  nuscenes_splits:                # P3 split -> nuscenes-devkit split (create_splits_scenes) or "all"
    train: train                  # the paper trains on nuScenes train ...
    test: val                     # ... and tests on nuScenes val
  navsim_splits:                  # P3 split -> data/world/navsim/navsim_logs/<folder>
    train: trainval
    test: test
  navsim_frame_interval: 1        # every n-th eligible NAVSIM frame is a sample (navtest uses 1)
  large_vehicle_length_m: 6.5     # NAVSIM has one "vehicle" class: longer boxes are labelled truck
  jpeg_quality: 90                # stored 448x252 / 672x168 model-input frames
  workers: 1                      # processes building nuScenes scenes in parallel (same output for any value)
  val_fraction: 0.0               # share of train scenes / logs held out as split "val" (demo profile: recipe and
                                  #   checkpoint choices are made there, never on test); 0 = no val split
  command:
    lateral_m: 2.0                # |x| at 3 s >= this: right (x > 0) / left (x < 0), as ST-P3
    stop_distance_m: 1.0          # ego moves less than this in 3 s: stop
  keyobjects:
    max_distance_m: 40.0          # farther objects are never key
    min_visibility: 2             # nuScenes visibility level 1..4 (1 = 0-40 % visible) kept from here up
    min_box_px: 4.0               # both sides of the clipped 2D box (stored-frame pixels)
    corridor_half_width_m: 2.5    # key if within this of the ego's own future path ...
    corridor_ahead_m: 10.0        # ... extended this far beyond its last point
    approach_gap_m: 4.0           # key if it comes this close to the ego within the horizon
    vru_distance_m: 15.0          # pedestrians, bicycles, motorcycles closer than this are key
    max_objects: 6                # at most this many per frame, nearest first
  action:
    stop_distance_m: 1.0          # an object moving less than this in 3 s stops
    turn_yaw_rad: 0.35            # heading change (~20 deg) beyond which it turns left/right
    lateral_m: 2.0                # lateral offset at 3 s (its own frame) beyond which it turns

dataset_report:
  paper_column: auto  # auto: show the paper's appendix numbers only for real nuScenes / NAVSIM data
  near_m: 10.0        # NAVSIM key-object position bins: Near <= near_m < Middle <= middle_m < Far
  middle_m: 25.0

model:
  base: tiny              # "tiny": build the tiny random Qwen2.5-VL below; else a local Qwen2.5-VL-3B-Instruct folder
  tiny:                   # sizes of the tiny model (embedded default only; ignored for a local folder)
    vocab_size: 2048      # upper bound of the BPE vocabulary trained on the training prompts + answers
    bpe_min_frequency: 2  # byte pairs seen once are not merged (no one-off number tokens)
    digits_per_token: 3   # longest digit run per pre-token: 3 (answers ~half as long) or 1 (Qwen2's own split)
    hidden_size: 128      # language model width
    intermediate_size: 256  # language model MLP width
    num_hidden_layers: 4  # language model depth (2 x 64 wide learnt the answer format far slower)
    num_attention_heads: 4  # head dim 32 (M-RoPE sections derived from it)
    num_key_value_heads: 2  # grouped-query attention, as in Qwen2.5
    max_position_embeddings: 4096  # prompt (~600) + answer tokens fit easily
    vision_depth: 2       # vision transformer blocks (the last one attends globally)
    vision_hidden_size: 32  # vision transformer width
    vision_intermediate_size: 64  # vision MLP width
    vision_num_heads: 2   # vision attention heads
    frame_pixels: 112896  # processor min = max pixels: 448x252 and 672x168 frames are kept unresized

sft:
  sources: [nuscenes, navsim]  # train one model on both benchmarks' train splits (paper: one model per benchmark)
  mode: fast              # the chain's thinking mode (recorded in models/sft/p3_mode.json; grpo and evaluate follow
                          #   it): fast = labels only (samples.parquet); detailed = the P3-CoT (cot.parquet)
  max_train_samples: 0    # per source; 0 = the whole train split
  register: true          # register the final folder as a version of tracking.registered_model
  history_dropout: 0.0    # share of train samples shown with an empty history ("[]"), the same ones in the warm-up
                          #   and SFT (a seeded hash of the sample id); > 0 lets this one SFT serve GRPO's no_history
                          #   ablation, whose prompts have none (demo: 0.05; docs/demo.md). 0 = the paper's prompts
  text_warmup:            # text-only LM steps on the train prompts (video left out) + answers before SFT, so the
    steps: 300            #   random tiny model learns the answer grammar (0 = off; paper profile: 0, Qwen writes JSON)
    batch_size: 8
    learning_rate: 3.0e-3 # AdamW; 5 % linear warm-up, then cosine to 0
    ego_motion_fraction: 0.0  # share of each batch that is fresh synthetic ego motion (data/ego_motion.py; demo: 0.5)
  trainer:                # trl.SFTConfig verbatim (paper: AdamW, lr 2e-5, batch 8; 1 epoch nuScenes / 2 NAVSIM)
    learning_rate: 3.0e-3 # tiny random model from scratch (6e-3 and 1.2e-2 measured worse; paper: 2e-5 from a 3B)
    lr_scheduler_type: cosine
    warmup_steps: 5
    num_train_epochs: 6     # tiny model after the text warm-up: 480 steps (paper: 1); docs/policy-sft-evaluate.md
    max_steps: -1           # > 0 overrides the epochs (smoke profile)
    per_device_train_batch_size: 2  # more updates per epoch on the small embedded train split
    gradient_accumulation_steps: 1
    optim: adamw_torch
    weight_decay: 0.0
    max_grad_norm: 1.0
    max_length: null      # never truncate: visual tokens sit in the prompt
    logging_steps: 1
    save_strategy: steps
    save_steps: 50
    save_total_limit: 2
    bf16: false           # paper scale: true
    activation_checkpointing: false  # TRL defaults to true; off for the tiny model (paper scale: true)
    dataloader_pin_memory: false  # CPU default (paper scale: true)
    dataloader_num_workers: 0

evaluate:
  models: [base, sft, grpo, distill/fast, constant_velocity, ego_mlp, gt]  # folders under models_dir (grpo = grpo/<grpo.variant>, distill/<mode>, adaptive), or the baselines
  benchmarks: [nuscenes, navsim]
  modes: [fast, detailed, adaptive]  # each model folder is scored in those of these modes it was trained for (p3_mode.json);
                          #   the untrained base in its neighbours' modes; reports/evaluate/runtime.md per mode
  max_samples: 0          # per benchmark; 0 = the whole test split
  navsim_cases: world/navsim/metric_cases  # p3-metric-case/1 JSONL folder, relative to common.data_dir (or absolute)
  generation:
    backend: hf           # hf: in-process generate; openai: a vLLM server (infra/vllm/serve.sh infer MODEL)
    max_new_tokens: 0     # 0 = derived: longest train answer in the model's tokenizer + 25 % (policy/budget.py)
    temperature: 0.0      # greedy
    top_p: 1.0
    batch_size: 8         # hf: prompts per generate call
    concurrency: 8        # openai: requests in flight
    base_url: http://127.0.0.1:8000/v1  # openai only
    served_model: p3-policy  # openai only: the server's --served-model-name
    timeout_s: 300        # openai only: per request
    api_key_env: OPENAI_API_KEY  # openai only: env var with the server's key (vllm serve --api-key); "" = none
  ego_mlp:
    hidden: 64            # hidden units of the 2-layer MLP
    epochs: 300           # full-batch Adam steps on the train split
    lr: 0.01

cot:                   # P3-CoT synthesis (stages/cot.py, src/autodrive_p3/data/cot)
  teacher: template    # template (offline, from the labels) | openai (an OpenAI-compatible server, see infra/vllm)
  sources: [nuscenes, navsim]
  splits: [train]      # CoT is training data; evaluation reads samples.parquet
  max_attempts: 3      # teacher calls per stage and sample before dropping it
  iou_threshold: 0.5   # teacher answer boxes must match the labels one to one at this IoU
  trajectory_tol_m: 0.1  # every teacher waypoint within this distance of the label (m)
  openai:
    base_url: http://127.0.0.1:8000/v1    # `vllm serve` of infra/vllm/teacher.yaml
    model: Qwen/Qwen2.5-VL-72B-Instruct   # served model name (--served-model-name)
    api_key_env: OPENAI_API_KEY           # env var with the key ("" for none); never logged
    temperature: 0.7     # > 0 so a regeneration draws a different chain
    max_tokens: 1536
    timeout_s: 300
    concurrency: 16      # requests in flight
    max_retries: 4       # on 429 / 5xx / timeout / connection error
    backoff_s: 2.0       # first backoff, doubles per retry

grpo:
  sources: [nuscenes]     # benchmarks in the RL set (paper: one model per benchmark; NAVSIM adds the PDMS term)
  mode: auto              # auto: the SFT model's mode (models/sft/p3_mode.json); fast / detailed must match it
  max_train_samples: 4    # per source; 0 = the whole train split
  eval_samples: 2         # per source, held-out prompts whose reward is measured before and after GRPO; 0 = skip
  eval_split: test        # held-out prompts from this split (demo profile: val, so that no choice looks at test)
  collapse_kl: 1.0        # a logged KL above this flags the run as collapsed (no-KL study); the run goes on
  collapse_drop: 0.5      # ... as does a 3-step running-mean reward 50 % below its best
  measure_kl: true        # beta 0 (no_kl): a frozen SFT copy still measures the logged KL, with no penalty
  pdms_workers: 2         # processes scoring a batch's NAVSIM PDMS terms (one trajectory per scorer call)
  variant: p3             # what `python -m stages.grpo` and the DVC stage `grpo` (in `dvc repro`) run
  ablations: [planning_only, no_kl, w1117, group4, no_history, image_only]  # the paper's; ablations.run picks
  variants:               # paper ablations: DVC stages grpo@<name>, folders models/grpo/<name>
    p3: {}                # P3-GRPO: rewards.weights (1:2:2:5), trainer below
    planning_only:        # SFT + only-planning GRPO (perception and prediction weights 0)
      weights: {perception: 0.0, prediction: 0.0}
    no_kl:                # the collapse study: no KL term, no reference model
      trainer: {beta: 0.0}
    w1117:                # reward weights 1:1:1:7
      weights: {format: 1.0, perception: 1.0, prediction: 1.0, planning: 7.0}
    group4:               # group size 4 instead of 8
      trainer: {num_generations: 4}
    no_history:           # the prompt's ego history trajectory left empty
      history: false
    image_only:           # the last frame as one image instead of the video clip
      video: false
  trainer:                # trl.GRPOConfig verbatim (paper: AdamW, lr 1e-6, group 8, beta 0.01, batch 256, 5/10 epochs)
    learning_rate: 1.0e-4 # tiny random model: far above the paper's 1e-6 so a few steps visibly move it
    lr_scheduler_type: constant
    optim: adamw_torch
    weight_decay: 0.0
    max_grad_norm: 1.0
    beta: 0.01            # KL weight to the SFT reference (paper 0.01)
    epsilon: 0.2          # PPO clip
    loss_type: grpo       # per-sequence mean, then batch mean (the paper's algorithm)
    scale_rewards: group  # advantage = (R - group mean) / group std (the paper's algorithm)
    num_generations: 8    # group size (paper 8)
    temperature: 0.7      # rollouts; paper 1.0 (profile). Tiny default: at 1.0 sampled answers never parse, every group has zero variance; at 0.7 groups carry signal (docs/grpo.md)
    max_completion_length: 0  # 0 = derived like evaluate.generation.max_new_tokens (stage-resolved); paper: 1024
    per_device_train_batch_size: 8  # completions per device and step (1 prompt x 8 here; paper: 256 prompts/step)
    gradient_accumulation_steps: 1
    num_train_epochs: 1
    max_steps: 2          # tiny default: 2 steps; -1 = epochs decide (paper profile)
    logging_steps: 1
    save_strategy: steps
    save_steps: 1         # checkpoint every N steps (resumable; logged to MLflow)
    eval_strategy: "no"   # "steps": the held-out reward every eval_steps too (demo profile), not only before / after
    eval_steps: 1
    save_total_limit: 2
    bf16: false           # paper scale: true
    activation_checkpointing: false  # paper scale: true (gradient checkpointing)
    dataloader_num_workers: 0
    dataloader_pin_memory: false  # CPU default; paper scale: true
    use_vllm: false       # paper scale: true, rollouts from `trl vllm-serve` (docs/grpo.md; image prompts only)
    vllm_mode: server     # server: a separate vLLM process (infra/vllm); colocate: same process
    vllm_server_host: 127.0.0.1
    vllm_server_port: 8000

distill:                  # rejection-sampling distillation, DVC stages distill@fast / distill@detailed (stages/distill.py)
  modes: [fast]           # the students trained (distill@<mode>; one not listed writes only skipped.json). The
                          #   embedded default trains the fast chain (docs/thinking-modes.md: its detailed SFT is
                          #   ~7x slower here); the detailed chain: infra/profiles/modes.yaml
  sources: [nuscenes]     # benchmarks whose train prompts the P3-GRPO model (models/grpo/<grpo.variant>) answers
  max_train_samples: 8    # prompts per source; 0 = the whole train split
  samples_per_prompt: 4   # K answers drawn per prompt, in the teacher's trained mode (its p3_mode.json)
  threshold: 0.3          # kept: the answer parses and its normalized P3 reward (weighted rewards / the weights of
                          #   the terms that apply: 0..1, format alone 0.1 on nuScenes) is at least this
  temperature: 0.7        # teacher sampling (as grpo.trainer.temperature: the tiny model's answers still parse)
  top_p: 1.0
  max_new_tokens: 0       # 0 = derived: longest train answer in the teacher's mode + 25 % (policy/budget.py)
  batch_size: 8           # prompts per generate call
  trainer:                # trl.SFTConfig verbatim for the student, which starts from the P3-GRPO model
    learning_rate: 1.0e-3 # tiny model; paper scale: like SFT's 2e-5
    lr_scheduler_type: cosine
    warmup_steps: 2
    num_train_epochs: 2   # over the kept answers (fast: think sections emptied; detailed: whole)
    max_steps: -1         # > 0 overrides the epochs
    per_device_train_batch_size: 2
    gradient_accumulation_steps: 1
    optim: adamw_torch
    weight_decay: 0.0
    max_grad_norm: 1.0
    max_length: null      # never truncate: visual tokens sit in the prompt
    logging_steps: 1
    save_strategy: steps
    save_steps: 10        # checkpoints in models/distill-checkpoints/<mode>: a rerun resumes from the last
    save_total_limit: 2
    bf16: false           # paper scale: true
    activation_checkpointing: false  # paper scale: true
    dataloader_pin_memory: false  # CPU default (paper scale: true)
    dataloader_num_workers: 0

adaptive:                 # the adaptive thinking mode, DVC stage adaptive (stages/adaptive.py, docs/thinking-modes.md;
                          #   beyond the paper): the model decides per scene whether to reason
  train: false            # off in the embedded default (measured: the tiny model never reasons there, think fraction 0,
                          #   and the stage + its evaluation cost ~2-4 min of the 15-min make repro; docs/thinking-modes.md);
                          #   on: -S adaptive.train=true and adaptive in evaluate.models (the paper profile does).
                          #   false: the stage writes only models/adaptive/skipped.json (evaluate refuses it by name)
  sources: [nuscenes]     # benchmarks whose train prompts it trains on (NAVSIM adds the PDMS reward term)
  max_train_samples: 8    # prompts per source; 0 = the whole train split
  think_fraction: 0.5     # warm start from models/sft: this share of the prompts gets the detailed target, the rest
                          #   the fast one (seeded), all with the adaptive prompt, so the model can write both
  margin: 0.05            # the fast answers win when their mean normalized P3 reward (0..1) is at least the
                          #   detailed ones' minus this; the detailed ones when they are more than this better
  bonus: 1.0              # weight of the adaptive reward term (1 for a completion whose choice won), in the units
                          #   of rewards.weights (their sum is 10: a bonus of 1 = 0.1 of normalized reward)
  sft:                    # trl.SFTConfig verbatim for the warm start
    learning_rate: 1.0e-3 # tiny model; paper scale: like SFT's 2e-5
    lr_scheduler_type: cosine
    warmup_steps: 2
    num_train_epochs: 2   # over the mixed targets
    max_steps: -1         # > 0 overrides the epochs
    per_device_train_batch_size: 2
    gradient_accumulation_steps: 1
    optim: adamw_torch
    weight_decay: 0.0
    max_grad_norm: 1.0
    max_length: null      # never truncate: visual tokens sit in the prompt
    logging_steps: 1
    save_strategy: steps
    save_steps: 10        # checkpoints in models/adaptive-checkpoints/sft: a rerun resumes from the last
    save_total_limit: 2
    bf16: false           # paper scale: true
    activation_checkpointing: false  # paper scale: true
    dataloader_pin_memory: false  # CPU default (paper scale: true)
    dataloader_num_workers: 0
  grpo:                   # trl.GRPOConfig verbatim for the adaptive GRPO (as grpo.trainer; groups of num_generations
                          #   completions of one prompt: the adaptive term compares their fast and detailed answers)
    learning_rate: 1.0e-4 # tiny model, as grpo.trainer
    lr_scheduler_type: constant
    optim: adamw_torch
    weight_decay: 0.0
    max_grad_norm: 1.0
    beta: 0.01            # KL weight to the warm-start reference
    epsilon: 0.2
    loss_type: grpo
    scale_rewards: group
    num_generations: 4    # group size: both choices must occur in a group for the term to separate them
    temperature: 0.7
    max_completion_length: 0  # 0 = derived: the detailed budget (an adaptive answer may reason; policy/budget.py)
    per_device_train_batch_size: 4  # 1 prompt x 4 completions per step
    gradient_accumulation_steps: 1
    num_train_epochs: 1
    max_steps: 2          # tiny default: 2 steps (the default dvc repro's budget); -1 = epochs decide
    logging_steps: 1
    save_strategy: steps
    save_steps: 1         # checkpoints in models/adaptive-checkpoints/grpo
    save_total_limit: 2
    bf16: false           # paper scale: true
    activation_checkpointing: false  # paper scale: true
    dataloader_num_workers: 0
    dataloader_pin_memory: false
    use_vllm: false       # video prompts: HF generation (docs/grpo.md)

register:                 # the model registry (stages/register.py, docs/registry.md): one registered model per
                          #   benchmark and mode, <tracking.registered_model>-<benchmark>-<mode>
  skip: [base, adaptive]  # evaluate.models never registered (base: the untrained tiny model; adaptive: a few-step
                          #   measurement of the mode, not a candidate: docs/thinking-modes.md); baselines never are
  primary:                # the metric that must win against each reference: paired-bootstrap 95 % CI lower bound > 0
    nuscenes: stp3/l2_avg
    navsim: pdms_v1
  margins:                # the other gated metrics: mean worsening against a reference at most this (metric's unit)
    unparsable_rate: 0.02
    stp3/collision_avg: 0.1   # percent
    uniad/l2_avg: 0.05        # m
    uniad/collision_avg: 0.1  # percent
    epdms_v2: 0.01
  baselines: [constant_velocity, ego_mlp]  # evaluate baselines each candidate is gated against besides @champion
  baseline_gate: advisory # required: it must pass them too (paper profile); advisory: the checks are run and kept
                          #   in decision.json but do not decide (the tiny model does not beat them: README "Results")
  max_unparsable_rate: 0.5  # absolute gate: a candidate answering worse than this is never promoted
  n_boot: 2000            # bootstrap replicates of each paired comparison (seeded by common.seed)

launch:                   # how sft / grpo start (python -m autodrive_p3.launch; docs/multi-node.md); env P3_<KEY> wins
  num_machines: 1         # nodes in the job (P3_NUM_MACHINES; the Slurm / Kubernetes templates set it)
  machine_rank: 0         # this node's index, 0 = the main node (P3_MACHINE_RANK; per node)
  main_process_ip: 127.0.0.1  # the main node's address: the rendezvous (P3_MAIN_PROCESS_IP)
  main_process_port: 29500    # its rendezvous port (P3_MAIN_PROCESS_PORT)
  num_processes: 1        # processes over all nodes (8 GPUs x N nodes); 1 + no config = one plain python process
  config: ""              # accelerate config: infra/accelerate/zero2.yaml | zero3.yaml (DeepSpeed); "" = DDP
ablations:                # the on-demand GRPO ablations (docs/grpo.md); only these are stages of ablations/dvc.yaml
  run: []                 # from grpo.ablations, e.g. [no_kl]; none: a bare `dvc status` after `dvc repro` is clean

closed_loop:              # the policy drives in the reactive synthetic world (stages/closed_loop.py, docs/closed-loop.md)
  seed: 1000003           # scenario seed: must differ from common.seed (every training / test split is drawn from it)
  episodes: 4             # held-out NAVSIM-style scenes 0..episodes-1 of that seed (one per intention at 4)
  duration_s: 10.0        # policy control per episode, after a 1.5 s warm-up by the world's driver (4-frame history)
  policies: [expert, constant_velocity, ego_mlp, grpo]  # expert = the world's own driver; baselines; model folders (grpo = grpo/<grpo.variant>)
  command_mix: {left: 0.25, right: 0.25, stop: 0.25, straight: 0.25}  # intentions of the scenes (turns, lights, queues, crossings)
  gifs: 1                 # episodes per policy written as GIFs (camera + BEV with the plan)
  penalties:              # driving score = route completion x prod(penalty ** count) (CARLA leaderboard values)
    collision_pedestrian: 0.5  # per at-fault collision with a pedestrian or cyclist
    collision_vehicle: 0.6     # per at-fault collision with a vehicle
    red_light: 0.7             # per red light run
