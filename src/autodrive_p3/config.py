"""Typed, strict view of ``params.yaml``.

One frozen dataclass per params section. Loading is strict: an unknown key, a missing key, a value of the wrong
type or a value a ``__post_init__`` check rejects raises :class:`ConfigError` naming the file, the section and the
key. Checks are pure (no argv, no filesystem), so a config can be built in a test from a dict.

Sections that hold another library's settings verbatim (``grpo.trainer`` -> ``trl.GRPOConfig``) are typed as
``dict[str, Any]`` here and are validated by that library's own config class when the stage builds it.

Example:
    >>> cfg = from_dict(CommonConfig, {"seed": 0, "data_dir": "data", "models_dir": "models",
    ...                                "reports_dir": "reports"}, "common")
    >>> cfg.seed
    0
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml

PARAMS_FILE = "params.yaml"
# The shipped defaults (a copy of the repository's params.yaml, kept identical by tests/test_wiring.py): what the
# CLI reads when run outside a checkout without --params.
PACKAGED_PARAMS = Path(__file__).with_name("params.default.yaml")


def find_params(start: str | Path | None = None) -> Path:
    """The params file a command should read: ``params.yaml`` in ``start`` (cwd) or the nearest folder above it,
    else the packaged defaults."""
    here = Path(start or Path.cwd()).resolve()
    return next((d / PARAMS_FILE for d in (here, *here.parents) if (d / PARAMS_FILE).is_file()), PACKAGED_PARAMS)


class ConfigError(ValueError):
    """A params file does not match its typed schema. The message names file, section and key."""


# --------------------------------------------------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CommonConfig:
    """Shared by every stage. Paths are relative to the repository root."""

    seed: int
    data_dir: str
    models_dir: str
    reports_dir: str

    def __post_init__(self) -> None:
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")


@dataclass(frozen=True)
class TrackingConfig:
    """Where runs are recorded. ``MLFLOW_TRACKING_URI`` in the environment overrides ``uri``."""

    uri: str
    experiment: str
    registered_model: str

    def __post_init__(self) -> None:
        if not self.experiment:
            raise ValueError("experiment must be a non-empty name")


@dataclass(frozen=True)
class RewardWeightsConfig:
    """Weights of the P3-GRPO reward components (paper: format:perception:prediction:planning = 1:2:2:5).

    ``pdms`` weighs the NAVSIM PDM-score term, which the paper adds to the planning reward (so it defaults to the
    planning weight); it is ignored on nuScenes.
    """

    format: float
    perception: float
    prediction: float
    planning: float
    pdms: float

    def __post_init__(self) -> None:
        for name in ("format", "perception", "prediction", "planning", "pdms"):
            if getattr(self, name) < 0:
                raise ValueError(f"weights.{name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class RewardsConfig:
    """P3-GRPO rewards (``autodrive_p3.rewards``): weights and the parameters of the parameterised rewards."""

    weights: RewardWeightsConfig
    l2_max: float  # m, clip of the mean L2 inside the planning reward
    iou_threshold: float  # a matched box pair is a true positive at IoU >= this
    format_gate: bool  # a format reward of 0 zeroes every other reward (the authors' release)
    pdms_version: Literal["v1", "v2"]  # NAVSIM score used in the planning term

    def __post_init__(self) -> None:
        if not self.l2_max > 0:
            raise ValueError(f"l2_max must be > 0, got {self.l2_max}")
        if not 0 < self.iou_threshold <= 1:
            raise ValueError(f"iou_threshold must be in (0, 1], got {self.iou_threshold}")


@dataclass(frozen=True)
class WorldSourceConfig:
    """Size and traffic knobs of one synthetic source (nuScenes-style scenes or NAVSIM-style logs)."""

    scenes: int  # nuScenes: scenes; NAVSIM: logs
    keyframes: int  # 2 Hz key frames per scene / log
    width: int  # camera image size (px); intrinsics scale with it
    height: int
    lanes_min: int  # lanes per direction, drawn per scene in [min, max]
    lanes_max: int
    speed_limit: tuple[float, float]  # m/s range, drawn per scene
    traffic_density: float  # moving vehicles per 100 m of lane
    parked_density: float  # parked cars per 100 m of shoulder
    pedestrian_density: float  # pedestrians per 100 m of sidewalk
    cyclist_rate: float  # probability of a cyclist / motorcyclist ahead in the ego lane
    command_mix: dict[str, float]  # weights of the ego's intention per scene: left, right, stop, straight
    test_fraction: float  # share of scenes / logs in the test split

    def __post_init__(self) -> None:
        if self.scenes < 1 or self.keyframes < 14:
            raise ValueError(f"scenes must be >= 1 and keyframes >= 14, got {self.scenes}, {self.keyframes}")
        if self.width < 16 or self.height < 16:
            raise ValueError(f"width and height must be >= 16, got {self.width}x{self.height}")
        if not 1 <= self.lanes_min <= self.lanes_max <= 3:
            raise ValueError(f"need 1 <= lanes_min <= lanes_max <= 3, got {self.lanes_min}, {self.lanes_max}")
        if not 0 < self.speed_limit[0] <= self.speed_limit[1]:
            raise ValueError(f"speed_limit must be an increasing positive range, got {self.speed_limit}")
        if set(self.command_mix) != {"left", "right", "stop", "straight"} or min(self.command_mix.values()) < 0:
            raise ValueError(f"command_mix needs non-negative left, right, stop, straight, got {self.command_mix}")
        if sum(self.command_mix.values()) <= 0:
            raise ValueError("command_mix weights sum to 0")
        if min(self.traffic_density, self.parked_density, self.pedestrian_density) < 0:
            raise ValueError("densities must be >= 0")
        if not 0 <= self.cyclist_rate <= 1 or not 0 <= self.test_fraction < 1:
            raise ValueError("cyclist_rate must be in [0, 1] and test_fraction in [0, 1)")


@dataclass(frozen=True)
class WorldConfig:
    """The synthetic driving world (stage ``world``)."""

    scale: Literal["default", "paper"]  # paper: 850 nuScenes scenes x 40 key frames, 1382 NAVSIM logs x 97 frames
    version: str  # nuScenes version folder, e.g. v1.0-p3synth
    supersample: int  # render at N x the resolution and downscale (anti-aliasing)
    jpeg_quality: int
    workers: int  # processes for scene building (1: in-process)
    nuscenes: WorldSourceConfig
    navsim: WorldSourceConfig

    def __post_init__(self) -> None:
        if not self.version.startswith("v1.0-"):
            raise ValueError(f"version must look like v1.0-<name>, got {self.version!r}")
        if not 1 <= self.supersample <= 4 or not 1 <= self.jpeg_quality <= 100 or self.workers < 1:
            raise ValueError("supersample must be in 1..4, jpeg_quality in 1..100, workers >= 1")


# build_data's labelling rules (applied by data.keyobjects); defined here so that config imports nothing from data.


@dataclass(frozen=True)
class KeyObjectRule:
    """Which annotated objects become key objects (the order of the tests: :mod:`autodrive_p3.data.keyobjects`)."""

    max_distance_m: float  # objects farther than this from the ego origin are never key
    min_visibility: int  # nuScenes visibility level 1..4 (1 = 0-40 % visible); lower levels are dropped
    min_box_px: float  # both sides of the clipped 2D box, in the stored frame's pixels
    corridor_half_width_m: float  # half width of the ego corridor around its own future path
    corridor_ahead_m: float  # the corridor continues this far beyond the last future point
    approach_gap_m: float  # an object that comes this close to the ego within the horizon is key
    vru_distance_m: float  # vulnerable road users closer than this are key
    max_objects: int  # at most this many key objects per frame, nearest first

    def __post_init__(self) -> None:
        for name in ("max_distance_m", "corridor_half_width_m", "corridor_ahead_m", "approach_gap_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 1 <= self.min_visibility <= 4:
            raise ValueError(f"min_visibility must be in 1..4, got {self.min_visibility}")
        if self.max_objects < 0:
            raise ValueError(f"max_objects must be >= 0, got {self.max_objects}")


@dataclass(frozen=True)
class ActionRule:
    """Thresholds of an object's future action over 3 s (see :func:`object_action`)."""

    stop_distance_m: float  # moves less than this over 3 s -> stop
    turn_yaw_rad: float  # heading change (CCW +) at 3 s beyond which it turns
    lateral_m: float  # lateral offset (left +) at 3 s beyond which it turns

    def __post_init__(self) -> None:
        if self.stop_distance_m < 0 or self.turn_yaw_rad <= 0 or self.lateral_m <= 0:
            raise ValueError(f"action thresholds must be positive, got {self}")


@dataclass(frozen=True)
class CommandRule:
    """The ego's planning command from its own 3 s future (answer frame), see :func:`ego_command`."""

    lateral_m: float  # |x| at 3 s beyond which the command is right (x > 0) or left (x < 0); ST-P3 uses 2 m
    stop_distance_m: float  # the ego "barely moves": its 3 s displacement is below this

    def __post_init__(self) -> None:
        if self.lateral_m <= 0 or self.stop_distance_m < 0:
            raise ValueError(f"command thresholds must be positive, got {self}")


@dataclass(frozen=True)
class BuildDataConfig:
    """P3 data build (stage ``build_data``): the dataset roots, which splits of them, and the labelling rules."""

    nuscenes_root: str  # nuScenes dataroot, relative to common.data_dir (or absolute)
    navsim_root: str  # folder holding navsim_logs/ and sensor_blobs/, relative to common.data_dir (or absolute)
    nuscenes_version: str  # version folder of the nuScenes dataroot (v1.0-trainval, v1.0-mini, ...)
    nuscenes_splits: dict[str, str]  # P3 split (train/val/test) -> devkit split name or "all"
    navsim_splits: dict[str, str]  # P3 split -> navsim_logs/<folder>
    navsim_frame_interval: int  # every n-th eligible NAVSIM frame becomes a sample (navtest: 1)
    large_vehicle_length_m: float  # NAVSIM "vehicle" boxes longer than this are trucks
    jpeg_quality: int  # of the stored model-input frames
    workers: int  # processes building nuScenes scenes in parallel (same output for any value)
    val_fraction: float  # share of the train split's scenes / logs held out as split "val" (recipe choices)
    command: CommandRule
    keyobjects: KeyObjectRule
    action: ActionRule

    def __post_init__(self) -> None:
        from autodrive_p3.types import SPLITS

        for name in ("nuscenes_splits", "navsim_splits"):
            bad = sorted(set(getattr(self, name)) - set(SPLITS))
            if bad:
                raise ValueError(f"{name}: {bad[0]!r} is not a P3 split {SPLITS}")
        if self.navsim_frame_interval < 1:
            raise ValueError(f"navsim_frame_interval must be >= 1, got {self.navsim_frame_interval}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100, got {self.jpeg_quality}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")


@dataclass(frozen=True)
class DatasetReportConfig:
    """Dataset statistics (stage ``dataset_report``): the paper appendix tables and plots."""

    paper_column: Literal["auto", "on", "off"]  # auto: the paper's numbers only when the data is real
    near_m: float  # NAVSIM position bins: distance <= near_m is Near ...
    middle_m: float  # ... <= middle_m Middle, farther Far

    def __post_init__(self) -> None:
        if not 0 < self.near_m < self.middle_m:
            raise ValueError(f"expected 0 < near_m < middle_m, got {self.near_m}, {self.middle_m}")


@dataclass(frozen=True)
class TinyModelConfig:
    """Sizes of the embedded default's tiny Qwen2.5-VL (random weights); see :mod:`autodrive_p3.policy.tiny`."""

    vocab_size: int  # upper bound of the BPE vocabulary trained on the prompts and answers
    bpe_min_frequency: int  # a byte pair seen fewer times in the corpus is never merged
    digits_per_token: int  # longest digit run one pre-token holds: 3 (shorter answers) or 1 (Qwen2's split)
    hidden_size: int
    intermediate_size: int
    num_hidden_layers: int
    num_attention_heads: int
    num_key_value_heads: int
    max_position_embeddings: int
    vision_depth: int
    vision_hidden_size: int
    vision_intermediate_size: int
    vision_num_heads: int
    frame_pixels: int  # processor min = max pixels of one frame (W x H of the stored frames)

    def __post_init__(self) -> None:
        if self.vocab_size < 300:
            raise ValueError(f"vocab_size must be >= 300 (256 bytes + special tokens), got {self.vocab_size}")
        if not 1 <= self.digits_per_token <= 3:
            raise ValueError(f"digits_per_token must be 1, 2 or 3, got {self.digits_per_token}")
        if self.bpe_min_frequency < 1:
            raise ValueError(f"bpe_min_frequency must be >= 1, got {self.bpe_min_frequency}")
        if self.hidden_size % self.num_attention_heads:
            raise ValueError("hidden_size must be divisible by num_attention_heads")
        if (self.hidden_size // self.num_attention_heads) % 8:
            raise ValueError("head dimension (hidden_size / num_attention_heads) must be a multiple of 8 (M-RoPE)")
        if self.num_attention_heads % self.num_key_value_heads:
            raise ValueError("num_attention_heads must be divisible by num_key_value_heads")
        if self.vision_hidden_size % self.vision_num_heads or (self.vision_hidden_size // self.vision_num_heads) % 4:
            raise ValueError("vision head dimension must be an integer multiple of 4 (2D rotary)")
        if self.frame_pixels % (28 * 28):
            raise ValueError(f"frame_pixels must be a multiple of 28 x 28 = 784, got {self.frame_pixels}")
        if min(self.num_hidden_layers, self.vision_depth, self.max_position_embeddings) < 1:
            raise ValueError("layer counts and max_position_embeddings must be >= 1")


@dataclass(frozen=True)
class ModelConfig:
    """Which base VLM. ``base: tiny`` builds the tiny model; anything else is a local Qwen2.5-VL folder."""

    base: str
    tiny: TinyModelConfig

    def __post_init__(self) -> None:
        if not self.base:
            raise ValueError("base must be 'tiny' or the path of a local Qwen2.5-VL folder")


GRPO_VARIANT_KEYS = ("weights", "trainer", "history", "video")
REWARD_COMPONENTS = ("format", "perception", "prediction", "planning", "pdms")


@dataclass(frozen=True)
class GRPOVariant:
    """One GRPO run's settings after its variant's overrides (:meth:`GRPOConfig.resolve`)."""

    weights: dict[str, float]  # reward component -> weight, over rewards.weights
    trainer: dict[str, Any]  # trl.GRPOConfig keys: grpo.trainer with the variant's trainer overrides
    history: bool  # false: the prompt's ego history trajectory is left empty (no_history)
    video: bool  # false: the last frame as one image instead of the clip (image_only)


@dataclass(frozen=True)
class GRPOConfig:
    """P3-GRPO (stage ``grpo``). ``trainer`` is ``trl.GRPOConfig`` verbatim (TRL checks it when the stage builds it).

    ``variants`` maps a variant name (the DVC ``grpo@<name>`` stage and ``models/grpo/<name>``) to overrides of the
    default run: ``weights`` (reward component -> weight, over ``rewards.weights``), ``trainer`` (keys of
    ``trl.GRPOConfig``, over ``trainer``), ``history`` (false: the prompt's history trajectory is empty) and
    ``video`` (false: the last frame as one image instead of the clip).
    """

    sources: tuple[str, ...]  # benchmarks in the RL set (the SFT model's prompts), trained as one dataset
    mode: Literal["auto", "fast", "detailed"]  # auto: the SFT model's mode; detailed reads cot.parquet, fast samples
    max_train_samples: int  # per source; 0 = the whole train split
    eval_samples: int  # per source, held-out prompts scored before and after (and every eval_steps); 0 = skip
    eval_split: Literal["val", "test"]  # where the held-out prompts come from (demo: val, so no choice sees test)
    collapse_kl: float  # a logged KL above this flags the run as collapsed (the no-KL study); never stops it
    collapse_drop: float  # ... as does a reward falling this fraction below its best running mean
    measure_kl: bool  # beta 0 (no_kl): a frozen SFT reference still measures the logged KL (no penalty)
    pdms_workers: int  # processes scoring the NAVSIM PDMS term of a batch (1 = in the trainer process)
    variant: str  # the variant `python -m stages.grpo` (and the DVC stage `grpo`) runs
    ablations: tuple[str, ...]  # the paper's ablations; `ablations.run` picks those ablations/dvc.yaml declares
    variants: dict[str, Any]
    trainer: dict[str, Any]

    def __post_init__(self) -> None:
        if not self.sources or any(s not in ("nuscenes", "navsim") for s in self.sources):
            raise ValueError(f"sources must be a non-empty subset of [nuscenes, navsim], got {list(self.sources)}")
        if self.pdms_workers < 1:
            raise ValueError(f"pdms_workers must be >= 1, got {self.pdms_workers}")
        if min(self.max_train_samples, self.eval_samples) < 0:
            raise ValueError("max_train_samples and eval_samples must be >= 0")
        if not 0 < self.collapse_drop <= 1 or self.collapse_kl <= 0:
            raise ValueError("collapse_drop must be in (0, 1] and collapse_kl > 0")
        if self.variant not in self.variants:
            raise ValueError(f"variant {self.variant!r} is not one of variants {sorted(self.variants)}")
        if set(self.ablations) - set(self.variants):
            raise ValueError(f"ablations must name variants of grpo.variants, got {list(self.ablations)}")
        for name, v in self.variants.items():
            v = v or {}
            if not isinstance(v, dict) or set(v) - set(GRPO_VARIANT_KEYS):
                raise ValueError(f"variants.{name}: expected a mapping with keys from {GRPO_VARIANT_KEYS}, got {v!r}")
            bad = set(v.get("weights") or {}) - set(REWARD_COMPONENTS)
            if bad:
                raise ValueError(f"variants.{name}.weights: unknown component {sorted(bad)[0]!r}")
        for key in ("output_dir", "reward_weights", "report_to", "seed", "remove_unused_columns"):
            if key in self.trainer:
                raise ValueError(f"trainer.{key} is set by the stage; remove it from params")

    def resolve(self, name: str) -> GRPOVariant:
        """Variant ``name``'s settings: its overrides over the defaults (weights, trainer, history, video)."""
        if name not in self.variants:
            raise ValueError(f"unknown grpo variant {name!r} (known: {', '.join(sorted(self.variants))})")
        v = self.variants[name] or {}
        return GRPOVariant(
            weights=dict(v.get("weights") or {}),
            trainer={**self.trainer, **(v.get("trainer") or {})},
            history=bool(v.get("history", True)),
            video=bool(v.get("video", True)),
        )


@dataclass(frozen=True)
class TextWarmupConfig:
    """Text-only language-model steps on the train prompts (without their video) and answers before SFT."""

    steps: int  # 0 = off
    batch_size: int
    learning_rate: float  # AdamW, 5 % linear warm-up then cosine decay to 0
    ego_motion_fraction: float  # share of each batch drawn from synthetic ego motions (data/ego_motion.py)

    def __post_init__(self) -> None:
        if not 0.0 <= self.ego_motion_fraction < 1.0:
            raise ValueError(f"ego_motion_fraction must be in [0, 1), got {self.ego_motion_fraction}")
        if self.steps < 0 or self.batch_size < 1 or not self.learning_rate > 0:
            raise ValueError(
                f"need steps >= 0, batch_size >= 1, learning_rate > 0; got {self.steps}, {self.batch_size}, "
                f"{self.learning_rate}"
            )


@dataclass(frozen=True)
class SFTConfig:
    """Cold-start SFT. ``trainer`` is ``trl.SFTConfig`` verbatim (checked by TRL when the stage builds it)."""

    sources: tuple[str, ...]  # benchmarks in the training set (one model over all of them)
    mode: Literal["fast", "detailed"]  # fast: labels only (samples.parquet); detailed: with CoT (cot.parquet)
    max_train_samples: int  # per source; 0 = the whole train split
    register: bool  # register the final model folder as a version of tracking.registered_model
    history_dropout: float  # share of train samples shown without their history trajectory (training.sft)
    text_warmup: TextWarmupConfig
    trainer: dict[str, Any]

    def __post_init__(self) -> None:
        if not self.sources or any(s not in ("nuscenes", "navsim") for s in self.sources):
            raise ValueError(f"sources must be a non-empty subset of [nuscenes, navsim], got {list(self.sources)}")
        if not 0.0 <= self.history_dropout < 1.0:
            raise ValueError(f"history_dropout must be in [0, 1), got {self.history_dropout}")
        if self.max_train_samples < 0:
            raise ValueError("max_train_samples must be >= 0")
        for key in ("output_dir", "dataset_kwargs", "remove_unused_columns", "report_to", "seed"):
            if key in self.trainer:
                raise ValueError(f"trainer.{key} is set by the stage; remove it from params")


@dataclass(frozen=True)
class DistillConfig:
    """Rejection-sampling distillation (stages ``distill@fast`` / ``distill@detailed``, stages/distill.py).

    The P3-GRPO model (``models/grpo/<grpo.variant>``) answers each train prompt ``samples_per_prompt`` times in
    its trained mode; an answer is kept when it parses and its normalized P3 reward (the weighted reward over the
    weights of the terms that apply, in [0, 1]) is at least ``threshold``. A student that starts from the same model
    is then fine-tuned on the kept answers (``trainer``: ``trl.SFTConfig`` verbatim): fast with the think sections
    emptied, detailed whole.
    """

    # the students trained; dvc.yaml's distill@<mode> of a mode not listed only records that it was skipped
    modes: tuple[Literal["fast", "detailed"], ...]
    sources: tuple[str, ...]  # benchmarks whose train prompts are sampled (NAVSIM adds the PDMS reward term)
    max_train_samples: int  # prompts per source; 0 = the whole train split
    samples_per_prompt: int  # K answers drawn per prompt
    threshold: float  # kept: normalized reward >= this (in [0, 1])
    temperature: float  # sampling temperature of the teacher (> 0)
    top_p: float
    max_new_tokens: int  # 0 = derived from the train answers in the teacher's mode (policy/budget.py)
    batch_size: int  # prompts per generate call
    trainer: dict[str, Any]

    def __post_init__(self) -> None:
        if len(set(self.modes)) != len(self.modes):
            raise ValueError(f"modes must be fast / detailed without repeats, got {list(self.modes)}")
        if not self.sources or any(s not in ("nuscenes", "navsim") for s in self.sources):
            raise ValueError(f"sources must be a non-empty subset of [nuscenes, navsim], got {list(self.sources)}")
        if self.max_train_samples < 0 or self.max_new_tokens < 0:
            raise ValueError("max_train_samples and max_new_tokens must be >= 0 (0 = all / derived)")
        if self.samples_per_prompt < 1 or self.batch_size < 1:
            raise ValueError(
                f"samples_per_prompt and batch_size must be >= 1, got {self.samples_per_prompt}, {self.batch_size}"
            )
        if not 0.0 <= self.threshold <= 1.0:
            raise ValueError(f"threshold must be in [0, 1] (a normalized reward), got {self.threshold}")
        if not self.temperature > 0 or not 0 < self.top_p <= 1:
            raise ValueError(f"temperature must be > 0 and top_p in (0, 1], got {self.temperature}, {self.top_p}")
        for key in ("output_dir", "dataset_kwargs", "remove_unused_columns", "report_to", "seed"):
            if key in self.trainer:
                raise ValueError(f"trainer.{key} is set by the stage; remove it from params")


@dataclass(frozen=True)
class AdaptiveConfig:
    """The adaptive thinking mode (stage ``adaptive``, stages/adaptive.py; beyond the paper).

    From the chain's SFT model: a warm start on the adaptive prompt with a mix of fast and detailed targets (``sft``:
    ``trl.SFTConfig`` verbatim; ``think_fraction`` of the prompts get the detailed one), so the model can write
    both; then GRPO in adaptive mode (``grpo``: ``trl.GRPOConfig`` verbatim) on the P3 rewards plus the adaptive
    term (``rewards.adaptive``): weight ``bonus``, 1 for a completion whose choice the group's rewards back (fast
    when the fast answers' mean normalized reward is within ``margin`` of the detailed ones', detailed when it is
    more than ``margin`` better).
    """

    train: bool  # false: the stage only writes models/adaptive/skipped.json (the DVC graph stays static)
    sources: tuple[str, ...]  # benchmarks whose train prompts it trains on (NAVSIM adds the PDMS reward term)
    max_train_samples: int  # prompts per source; 0 = the whole train split
    think_fraction: float  # share of the warm-start prompts whose target reasons (the rest: the fast target)
    margin: float  # normalized reward (in [0, 1]) a fast answer may lose against the detailed ones and still win
    bonus: float  # weight of the adaptive reward term, in the units of rewards.weights
    sft: dict[str, Any]
    grpo: dict[str, Any]

    def __post_init__(self) -> None:
        if not self.sources or any(s not in ("nuscenes", "navsim") for s in self.sources):
            raise ValueError(f"sources must be a non-empty subset of [nuscenes, navsim], got {list(self.sources)}")
        if self.max_train_samples < 0:
            raise ValueError("max_train_samples must be >= 0 (0 = the whole train split)")
        if not 0.0 <= self.think_fraction <= 1.0:
            raise ValueError(f"think_fraction must be in [0, 1], got {self.think_fraction}")
        if not 0.0 <= self.margin <= 1.0 or self.bonus < 0:
            raise ValueError(f"margin must be in [0, 1] and bonus >= 0, got {self.margin}, {self.bonus}")
        for section, keys in (
            ("sft", ("output_dir", "dataset_kwargs", "remove_unused_columns", "report_to", "seed")),
            ("grpo", ("output_dir", "reward_weights", "report_to", "seed", "remove_unused_columns")),
        ):
            for key in keys:
                if key in getattr(self, section):
                    raise ValueError(f"{section}.{key} is set by the stage; remove it from params")


@dataclass(frozen=True)
class GenerationConfig:
    """How a policy answers: backend, sampling (greedy when temperature is 0), batching / concurrency."""

    backend: Literal["hf", "openai"]  # hf: transformers generate in process; openai: a vLLM server over HTTP
    max_new_tokens: int  # 0 = derived: longest train answer in the model's tokenizer + 25 % (policy/budget.py)
    temperature: float  # 0 = greedy
    top_p: float
    batch_size: int  # hf: prompts per generate call
    concurrency: int  # openai: requests in flight at once
    base_url: str  # openai: e.g. http://127.0.0.1:8000/v1 (infra/vllm/serve.sh infer)
    served_model: str  # openai: the server's --served-model-name
    timeout_s: float  # openai: per request
    # openai: the environment variable holding the server's API key ("" = send none); the key is never logged
    api_key_env: str = "OPENAI_API_KEY"

    def __post_init__(self) -> None:
        if self.max_new_tokens < 0 or self.batch_size < 1 or self.concurrency < 1:
            raise ValueError("max_new_tokens must be >= 0 (0 = derived), batch_size and concurrency >= 1")
        if self.temperature < 0 or not 0 < self.top_p <= 1:
            raise ValueError("temperature must be >= 0 and top_p in (0, 1]")
        if self.timeout_s <= 0:
            raise ValueError("timeout_s must be > 0")


@dataclass(frozen=True)
class EgoMLPConfig:
    """The ego-status MLP baseline (trained on the train split of each benchmark)."""

    hidden: int
    epochs: int
    lr: float

    def __post_init__(self) -> None:
        if self.hidden < 1 or self.epochs < 1 or self.lr <= 0:
            raise ValueError("hidden and epochs must be >= 1 and lr > 0")


@dataclass(frozen=True)
class EvaluateConfig:
    """Which policies answer which benchmarks' test splits, and how."""

    models: tuple[str, ...]  # model folders under models_dir, or baselines: constant_velocity, ego_mlp, gt
    benchmarks: tuple[str, ...]
    # thinking modes to score: each model folder in those it was trained for (stages/evaluate.py)
    modes: tuple[Literal["fast", "detailed", "adaptive"], ...]
    max_samples: int  # per benchmark; 0 = the whole test split
    navsim_cases: str  # p3-metric-case/1 JSONL folder under common.data_dir (or absolute); token = metric_ref
    generation: GenerationConfig
    ego_mlp: EgoMLPConfig

    def __post_init__(self) -> None:
        if not self.models or len(set(self.models)) != len(self.models):
            raise ValueError(f"models must be a non-empty list without repeats, got {list(self.models)}")
        if not self.benchmarks or any(b not in ("nuscenes", "navsim") for b in self.benchmarks):
            raise ValueError(f"benchmarks must be a subset of [nuscenes, navsim], got {list(self.benchmarks)}")
        if self.max_samples < 0:
            raise ValueError("max_samples must be >= 0")
        if not self.modes or len(set(self.modes)) != len(self.modes):
            raise ValueError(
                f"modes must be a non-empty list of fast / detailed / adaptive without repeats, got {list(self.modes)}"
            )


@dataclass(frozen=True)
class CotOpenAIConfig:
    """The ``openai`` CoT teacher: an OpenAI-compatible chat-completions endpoint (e.g. ``vllm serve``)."""

    base_url: str  # e.g. http://127.0.0.1:8000/v1
    model: str  # the served model name
    api_key_env: str  # name of the environment variable holding the key ("" = no key); the key is never logged
    temperature: float
    max_tokens: int
    timeout_s: float
    concurrency: int  # requests in flight
    max_retries: int  # on 429 / 5xx / timeouts / connection errors
    backoff_s: float  # first backoff; doubles per retry

    def __post_init__(self) -> None:
        if self.concurrency < 1:
            raise ValueError(f"concurrency must be >= 1, got {self.concurrency}")
        if self.max_retries < 0 or self.max_tokens < 1 or self.timeout_s <= 0 or self.backoff_s < 0:
            raise ValueError("max_retries >= 0, max_tokens >= 1, timeout_s > 0 and backoff_s >= 0 are required")


@dataclass(frozen=True)
class CotConfig:
    """The ``cot`` stage: which teacher, which samples, and the verification tolerances."""

    teacher: Literal["template", "openai"]
    sources: tuple[Literal["nuscenes", "navsim"], ...]
    splits: tuple[Literal["train", "val", "test"], ...]
    max_attempts: int  # teacher calls per stage and sample before the sample is dropped
    iou_threshold: float  # answer boxes must match the labels one to one at IoU >= this
    trajectory_tol_m: float  # every answer waypoint within this distance of the label
    openai: CotOpenAIConfig

    def __post_init__(self) -> None:
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1, got {self.max_attempts}")
        if not 0 < self.iou_threshold <= 1:
            raise ValueError(f"iou_threshold must be in (0, 1], got {self.iou_threshold}")
        if self.trajectory_tol_m < 0:
            raise ValueError(f"trajectory_tol_m must be >= 0, got {self.trajectory_tol_m}")
        if not self.sources or not self.splits:
            raise ValueError("sources and splits must not be empty")


@dataclass(frozen=True)
class RegisterConfig:
    """Registry versions of the evaluated models and the promotion gates (stages/register.py, docs/registry.md)."""

    skip: tuple[str, ...]  # model folders of evaluate.models never registered (base: untrained weights)
    primary: dict[str, str]  # benchmark -> metric that must win: paired-bootstrap 95 % CI lower bound > 0
    margins: dict[str, float]  # metric -> how much worse than a reference it may get (its own unit)
    baselines: tuple[str, ...]  # evaluate baselines each candidate is also gated against (besides @champion)
    baseline_gate: Literal["required", "advisory"]  # required: must pass them too; advisory: recorded, not deciding
    max_unparsable_rate: float  # absolute gate on the candidate's unparsable rate
    n_boot: int  # bootstrap replicates

    def __post_init__(self) -> None:
        if not self.primary or any(b not in ("nuscenes", "navsim") for b in self.primary):
            raise ValueError(f"primary must map benchmarks (nuscenes, navsim) to a metric, got {self.primary}")
        if any(v < 0 for v in self.margins.values()):
            raise ValueError(f"margins must be >= 0, got {self.margins}")
        if not 0.0 <= self.max_unparsable_rate <= 1.0:
            raise ValueError(f"max_unparsable_rate must be in [0, 1], got {self.max_unparsable_rate}")
        if self.n_boot < 100:
            raise ValueError(f"n_boot must be >= 100, got {self.n_boot}")


@dataclass(frozen=True)
class LaunchConfig:
    """How the training stages start (``python -m autodrive_p3.launch``); ``P3_<KEY>`` in the environment wins.

    One process on one machine without an accelerate config is a plain ``python -m stages.<name>``; anything else
    goes through ``accelerate launch`` with these values (``num_processes`` counts every machine's processes).
    """

    num_machines: int = 1
    machine_rank: int = 0
    main_process_ip: str = "127.0.0.1"
    main_process_port: int = 29500
    num_processes: int = 1
    config: str = ""  # an accelerate config file: infra/accelerate/zero2.yaml / zero3.yaml (DeepSpeed); "" = DDP

    def __post_init__(self) -> None:
        if self.num_machines < 1 or self.num_processes < self.num_machines:
            raise ValueError(
                f"num_processes ({self.num_processes}) must be >= num_machines ({self.num_machines}) >= 1"
            )
        if self.num_processes % self.num_machines:
            raise ValueError(
                f"num_processes {self.num_processes} is not a multiple of num_machines {self.num_machines}"
            )
        if not 0 <= self.machine_rank < self.num_machines:
            raise ValueError(f"machine_rank {self.machine_rank} is outside 0..{self.num_machines - 1}")


@dataclass(frozen=True)
class AblationsConfig:
    """The GRPO ablations that ``ablations/dvc.yaml`` declares (stages ``grpo@<name>``), picked from
    ``grpo.ablations``. None by default: DVC lists every declared stage that has not run, so a bare ``dvc status``
    after ``dvc repro`` is clean only when the on-demand stages are declared on demand too. Its own section, so that
    listing one does not change the ``grpo`` params of the default pipeline's stages."""

    run: tuple[str, ...] = ()


@dataclass(frozen=True)
class ClosedLoopPenaltiesConfig:
    """Multiplicative infraction penalties of the driving score (CARLA leaderboard / Bench2Drive values)."""

    collision_pedestrian: float = 0.5  # per at-fault collision with a pedestrian or cyclist
    collision_vehicle: float = 0.6  # per at-fault collision with a vehicle (moving, parked or broken down)
    red_light: float = 0.7  # per red light run

    def __post_init__(self) -> None:
        for name in ("collision_pedestrian", "collision_vehicle", "red_light"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"penalties.{name} must be in [0, 1], got {getattr(self, name)}")


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Closed-loop driving in the reactive synthetic world (stage ``closed_loop``, docs/closed-loop.md)."""

    seed: int = 1_000_003  # scenario seed; must differ from common.seed (the world every split is drawn from)
    episodes: int = 4  # held-out scenarios, scene indices 0..episodes-1 of the NAVSIM-style world
    duration_s: float = 10.0  # policy control time per episode (after the 1.5 s history warm-up)
    policies: tuple[str, ...] = ("expert", "constant_velocity", "ego_mlp", "grpo")  # grpo: grpo/<grpo.variant>
    command_mix: dict[str, float] = dataclasses.field(
        default_factory=lambda: {"left": 0.25, "right": 0.25, "stop": 0.25, "straight": 0.25}
    )
    gifs: int = 1  # episodes per policy written as GIFs (camera + BEV with the plan)
    penalties: ClosedLoopPenaltiesConfig = ClosedLoopPenaltiesConfig()

    def __post_init__(self) -> None:
        if self.seed < 0 or self.episodes < 1 or self.gifs < 0:
            raise ValueError(f"seed must be >= 0, episodes >= 1, gifs >= 0; got {self.seed}, {self.episodes}, "
                             f"{self.gifs}")  # fmt: skip
        if not self.duration_s >= 4.0:
            raise ValueError(f"duration_s must be >= 4 (comfort is checked on 4 s windows), got {self.duration_s}")
        if not self.policies or len(set(self.policies)) != len(self.policies):
            raise ValueError(f"policies must be a non-empty list without repeats, got {list(self.policies)}")
        if "gt" in self.policies:
            raise ValueError("policies: 'gt' is open-loop only (labels); the closed-loop upper bound is 'expert'")
        if set(self.command_mix) != {"left", "right", "stop", "straight"} or min(self.command_mix.values()) < 0:
            raise ValueError(f"command_mix needs non-negative left, right, stop, straight, got {self.command_mix}")
        if sum(self.command_mix.values()) <= 0:
            raise ValueError("command_mix weights sum to 0")


@dataclass(frozen=True)
class Params:
    """The whole of params.yaml."""

    common: CommonConfig
    tracking: TrackingConfig
    rewards: RewardsConfig
    world: WorldConfig

    build_data: BuildDataConfig
    dataset_report: DatasetReportConfig

    model: ModelConfig
    sft: SFTConfig
    evaluate: EvaluateConfig
    cot: CotConfig
    grpo: GRPOConfig
    distill: DistillConfig
    adaptive: AdaptiveConfig
    register: RegisterConfig
    launch: LaunchConfig = LaunchConfig()  # how training stages start (one process / accelerate + DeepSpeed)
    ablations: AblationsConfig = AblationsConfig()  # the on-demand GRPO ablations ablations/dvc.yaml declares
    closed_loop: ClosedLoopConfig = ClosedLoopConfig()  # the policy drives in the reactive world (beyond the paper)
    # Stage sections are added here as stages land; params.yaml and this class must agree key for key.

    def __post_init__(self) -> None:
        # ``grpo`` in evaluate.models / closed_loop.policies is the grpo stage's model, grpo/<grpo.variant>: the
        # folder both stages depend on (dvc.yaml), so `dvc exp run -S grpo.variant=no_kl` evaluates and drives
        # grpo/no_kl with no other override. Resolved here, so every reader sees the folder's name.
        trained = f"grpo/{self.grpo.variant}"
        for section, field in (("evaluate", "models"), ("closed_loop", "policies")):
            cfg = getattr(self, section)
            names = tuple(trained if n == "grpo" else n for n in getattr(cfg, field))
            if len(set(names)) != len(names):
                raise ValueError(f"{section}.{field}: 'grpo' is {trained}, which the list also names: {list(names)}")
            object.__setattr__(self, section, dataclasses.replace(cfg, **{field: names}))
        unknown = [a for a in self.ablations.run if a not in self.grpo.ablations]
        if unknown:
            raise ValueError(f"ablations.run: {unknown[0]!r} is not one of grpo.ablations {list(self.grpo.ablations)}")
        if self.grpo.variant in self.ablations.run:  # the root grpo stage and grpo@<variant> would share an output
            raise ValueError(
                f"ablations.run: {self.grpo.variant!r} is grpo.variant, which the root grpo stage trains "
                "(DVC refuses two stages with one output); leave it out of ablations.run"
            )


# --------------------------------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------------------------------


def read_yaml(text: str) -> Any:
    """Parse params-file text as DVC does: YAML 1.2 (ruamel.yaml, safe), not PyYAML's YAML 1.1.

    The two differ where it matters: ``dvc exp run -S`` rewrites params.yaml with ruamel, which writes the string
    ``"no"`` unquoted (in YAML 1.2 ``no`` is a string), and YAML 1.1 then reads ``eval_strategy: no`` as False
    (``grpo.trainer.save_strategy: False is not a valid IntervalStrategy``: every ``-S`` point of the default
    failed). Raises :class:`yaml.YAMLError` (the message of ruamel's error) on invalid YAML.
    """
    from ruamel.yaml import YAML, YAMLError

    try:
        return YAML(typ="safe", pure=True).load(text)
    except YAMLError as e:
        raise yaml.YAMLError(str(e)) from None


def load_params(path: str | Path = PARAMS_FILE) -> Params:
    """Read and validate a whole params file."""
    path = Path(path)
    try:
        raw = read_yaml(path.read_text())
    except FileNotFoundError as e:
        raise ConfigError(f"{path}: file not found") from e
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from e
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of sections at the top level")
    try:
        return from_dict(Params, raw, "")
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def from_dict(cls: type, raw: Any, where: str) -> Any:
    """Build dataclass ``cls`` from ``raw``; ``where`` is the dotted key path used in error messages."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{where or 'top level'}: expected a mapping, got {type(raw).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise ConfigError(f"{_join(where, unknown[0])}: unknown key (known: {', '.join(sorted(fields))})")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, f in fields.items():
        key = _join(where, name)
        if name not in raw:
            if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
                continue
            raise ConfigError(f"{key}: missing key")
        kwargs[name] = _coerce(hints[name], raw[name], key)
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"{where or 'top level'}: {e}") from None


def _coerce(tp: Any, value: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, key)
    if tp is Any:
        return value
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{key}: expected one of {list(args)}, got {value!r}")
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in (a for a in args if a is not type(None)):
            try:
                return _coerce(arg, value, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{key}: {value!r} matches none of {args}")
    if origin in (tuple, list):
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}: expected a list, got {type(value).__name__} {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"{key}: expected {len(args)} items, got {len(value)}")
            return tuple(_coerce(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
        item = args[0] if args else Any
        return tuple(_coerce(item, v, f"{key}[{i}]") for i, v in enumerate(value))
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a mapping, got {type(value).__name__} {value!r}")
        kt, vt = args if args else (Any, Any)
        return {_coerce(kt, k, key): _coerce(vt, v, _join(key, str(k))) for k, v in value.items()}
    if tp is float:
        # YAML reads 1e-6 as a string and 1 as an int; both are legitimate floats.
        if isinstance(value, bool):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        if isinstance(value, int | float):
            return float(value)
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                pass
        raise ConfigError(f"{key}: expected a number, got {type(value).__name__} {value!r}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(f"{key}: expected an integer, got {type(value).__name__} {value!r}")
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{key}: expected true or false, got {type(value).__name__} {value!r}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{key}: expected a string, got {type(value).__name__} {value!r}")
    raise ConfigError(f"{key}: unsupported type {tp!r} in the schema")  # a schema bug, not a user error


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def to_dict(cfg: Any) -> dict[str, Any]:
    """A plain, JSON-friendly dict of a config (for logging params)."""
    return dataclasses.asdict(cfg)


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}} -> {"a.b": 1}`` for trackers that want flat keys."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict):
            out.update(flatten(v, key))
        else:
            out[key] = v
    return out


__all__ = [
    "AdaptiveConfig",
    "BuildDataConfig",
    "DatasetReportConfig",
    "CommonConfig",
    "ConfigError",
    "EgoMLPConfig",
    "EvaluateConfig",
    "GenerationConfig",
    "GRPOConfig",
    "ModelConfig",
    "CotConfig",
    "CotOpenAIConfig",
    "Params",
    "RegisterConfig",
    "RewardWeightsConfig",
    "RewardsConfig",
    "SFTConfig",
    "TinyModelConfig",
    "TrackingConfig",
    "WorldConfig",
    "WorldSourceConfig",
    "flatten",
    "from_dict",
    "load_params",
    "to_dict",
]
