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
class TinyModelConfig:
    """Sizes of the embedded default's tiny Qwen2.5-VL (random weights); see :mod:`autodrive_p3.policy.tiny`."""

    vocab_size: int  # upper bound of the BPE vocabulary trained on the prompts and answers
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
class GRPOConfig:
    """P3-GRPO (stage ``grpo``). ``trainer`` is ``trl.GRPOConfig`` verbatim (TRL checks it when the stage builds it).

    ``variants`` maps a variant name (the DVC ``grpo@<name>`` stage and ``models/grpo/<name>``) to overrides of the
    default run: ``weights`` (reward component -> weight, over ``rewards.weights``), ``trainer`` (keys of
    ``trl.GRPOConfig``, over ``trainer``), ``history`` (false: the prompt's history trajectory is empty) and
    ``video`` (false: the last frame as one image instead of the clip).
    """

    sources: tuple[str, ...]  # benchmarks in the RL set (the SFT model's prompts), trained as one dataset
    mode: Literal["fast", "detailed"]  # prompt mode; detailed reads cot.parquet, fast samples.parquet
    max_train_samples: int  # per source; 0 = the whole train split
    eval_samples: int  # per source, held-out (test split) prompts scored before and after; 0 = skip
    collapse_kl: float  # a logged KL above this flags the run as collapsed (the no-KL study); never stops it
    collapse_drop: float  # ... as does a reward falling this fraction below its best running mean
    variant: str  # the variant `python -m stages.grpo` (and the DVC stage `grpo`) runs
    ablations: tuple[str, ...]  # the variants of ablations/dvc.yaml (on demand: grpo@<name>)
    variants: dict[str, Any]
    trainer: dict[str, Any]

    def __post_init__(self) -> None:
        if not self.sources or any(s not in ("nuscenes", "navsim") for s in self.sources):
            raise ValueError(f"sources must be a non-empty subset of [nuscenes, navsim], got {list(self.sources)}")
        if min(self.max_train_samples, self.eval_samples) < 0:
            raise ValueError("max_train_samples and eval_samples must be >= 0")
        if not 0 < self.collapse_drop <= 1 or self.collapse_kl <= 0:
            raise ValueError("collapse_drop must be in (0, 1] and collapse_kl > 0")
        if self.variant not in self.variants:
            raise ValueError(f"variant {self.variant!r} is not one of variants {sorted(self.variants)}")
        if set(self.ablations) - set(self.variants) or self.variant in self.ablations:
            raise ValueError(f"ablations must name variants other than {self.variant!r}, got {list(self.ablations)}")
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

    def resolve(self, name: str) -> dict[str, Any]:
        """The overrides of variant ``name`` with every key present: weights, trainer, history, video."""
        if name not in self.variants:
            raise ValueError(f"unknown grpo variant {name!r} (known: {', '.join(sorted(self.variants))})")
        v = self.variants[name] or {}
        return {
            "weights": dict(v.get("weights") or {}),
            "trainer": {**self.trainer, **(v.get("trainer") or {})},
            "history": bool(v.get("history", True)),
            "video": bool(v.get("video", True)),
        }


@dataclass(frozen=True)
class Params:
    """The whole of params.yaml."""

    common: CommonConfig
    tracking: TrackingConfig
    model: ModelConfig
    grpo: GRPOConfig
    # Stage sections are added here as stages land; params.yaml and this class must agree key for key.


# --------------------------------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------------------------------


def load_params(path: str | Path = PARAMS_FILE) -> Params:
    """Read and validate a whole params file."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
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
    "CommonConfig",
    "ConfigError",
    "GRPOConfig",
    "ModelConfig",
    "Params",
    "TinyModelConfig",
    "TrackingConfig",
    "flatten",
    "from_dict",
    "load_params",
    "to_dict",
]
