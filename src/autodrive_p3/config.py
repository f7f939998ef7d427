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
class Params:
    """The whole of params.yaml."""

    common: CommonConfig
    tracking: TrackingConfig
    rewards: RewardsConfig
    cot: CotConfig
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
    "CotConfig",
    "CotOpenAIConfig",
    "Params",
    "RewardWeightsConfig",
    "RewardsConfig",
    "TrackingConfig",
    "flatten",
    "from_dict",
    "load_params",
    "to_dict",
]
