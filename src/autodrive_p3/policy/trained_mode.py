"""The thinking mode a policy folder was trained in (``p3_mode.json``), and the checks that keep a chain in one mode.

The paper trains a fast model (the P3-CoT's six tags, think sections empty) and a detailed one (full reasoning);
a model answers well only in the prompt mode it was trained on. Every training stage records its mode in the
folder it publishes; the stages that read a trained folder check it, so an inconsistent chain (detailed GRPO from
a fast SFT model, a fast prompt to a detailed model) is refused with an error that names the keys, instead of
quietly scoring a mismatch. A folder without the file (the untrained base model, a local checkpoint) has no mode.

File: ``{"schema": "p3-mode/1", "modes": ["fast"], "key": "sft.mode"}``; ``key`` is the params key that chose it.

Example:
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = write_trained_mode(d, ["fast"], "sft.mode")
    >>> resolve_mode(d, "auto", "grpo.mode")
    'fast'
    >>> try:
    ...     resolve_mode(d, "detailed", "grpo.mode")
    ... except ModeMismatchError as e:
    ...     print(str(e).replace(str(d), "models/sft").split(": set")[0])
    grpo.mode is 'detailed', but models/sft/ was trained in fast mode (sft.mode, models/sft/p3_mode.json)
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from autodrive_p3.answer import PROMPT_MODES

FILE = "p3_mode.json"
SCHEMA = "p3-mode/1"


class ModeMismatchError(ValueError):
    """A params mode that contradicts the mode a model folder was trained in; the message names both keys."""


@dataclass(frozen=True)
class TrainedMode:
    modes: tuple[str, ...]  # the prompt modes the folder was trained for
    key: str  # the params key that chose them (sft.mode, grpo.mode, ...)
    file: Path


def write_trained_mode(folder: str | Path, modes: Sequence[str], key: str) -> Path:
    """Record ``modes`` (chosen by params key ``key``) in ``folder/p3_mode.json``."""
    bad = [m for m in modes if m not in PROMPT_MODES]
    if not modes or bad:
        raise ValueError(f"modes must be a non-empty subset of {PROMPT_MODES}, got {list(modes)}")
    path = Path(folder) / FILE
    path.write_text(json.dumps({"schema": SCHEMA, "modes": list(modes), "key": key}, indent=1) + "\n")
    return path


def read_trained_mode(folder: str | Path) -> TrainedMode | None:
    """The folder's record, or None when it has none (untrained, or trained elsewhere); a bad file raises."""
    path = Path(folder) / FILE
    if not path.is_file():
        return None
    try:
        raw = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from e
    if not isinstance(raw, dict) or raw.get("schema") != SCHEMA:
        raise ValueError(
            f"{path}: schema must be {SCHEMA!r}, got {raw.get('schema') if isinstance(raw, dict) else raw!r}"
        )
    modes, key = raw.get("modes"), raw.get("key")
    if not isinstance(modes, list) or not modes or any(m not in PROMPT_MODES for m in modes):
        raise ValueError(f"{path}: modes must be a non-empty list from {PROMPT_MODES}, got {modes!r}")
    if not isinstance(key, str) or not key:
        raise ValueError(f"{path}: key must name the params key that chose the mode, got {key!r}")
    return TrainedMode(tuple(modes), key, path)


def _trained_in(folder: Path, record: TrainedMode) -> str:
    return f"{folder}/ was trained in {' and '.join(record.modes)} mode ({record.key}, {record.file})"


def resolve_mode(folder: str | Path, requested: str, key: str, default: str | None = None) -> str:
    """The mode a stage training from ``folder`` runs in: ``requested`` (params ``key``) checked against the record.

    ``auto`` takes the folder's (single) recorded mode, or ``default`` when the folder has no record; an explicit
    mode must be one the folder was trained in (a folder without a record accepts any).
    """
    folder = Path(folder)
    record = read_trained_mode(folder)
    if requested == "auto":
        if record is None:
            if default is None:
                raise ModeMismatchError(f"{key} is 'auto', but {folder}/ records no mode ({FILE}): set {key}")
            return default
        if len(record.modes) != 1:
            raise ModeMismatchError(f"{key} is 'auto', but {_trained_in(folder, record)}: set {key} to one of them")
        return record.modes[0]
    if record is not None and requested not in record.modes:
        fix = f"set both keys to the same mode, or {key}: auto"
        raise ModeMismatchError(f"{key} is {requested!r}, but {_trained_in(folder, record)}: {fix}")
    return requested


def scored_modes(folder: str | Path, wanted: Sequence[str], key: str, chain: Sequence[str]) -> list[str]:
    """The modes ``folder`` is scored in: those of ``wanted`` (params ``key``) it was trained for.

    A folder without a record (the untrained base model) is scored in ``chain``: the modes of the trained models
    beside it, or ``wanted`` when there are none. A trained folder that ``wanted`` gives none of its modes raises.
    """
    record = read_trained_mode(folder)
    if record is None:
        return [m for m in wanted if m in chain] or list(wanted)
    modes = [m for m in wanted if m in record.modes]
    if not modes:
        raise ModeMismatchError(
            f"{key} is {list(wanted)}, but {_trained_in(Path(folder), record)}: add its mode to {key}"
        )
    return modes


def model_modes(params, folders: dict[str, Path | None]) -> dict[str, list[str]]:
    """The modes each policy (name -> its folder, None for a baseline) is scored in; every folder is checked
    before any model loads. ``params``: the whole params (``evaluate.modes``, ``sft.mode``).

    A trained folder is scored in those of ``evaluate.modes`` it was trained for; a folder without a record (the
    untrained base) in the fast / detailed modes of the trained folders beside it (none: ``sft.mode``; never
    adaptive: an untrained model has no choice to measure, and the detailed budget would only time its noise); a
    baseline once."""
    cfg = params.evaluate
    records = [read_trained_mode(f) for f in folders.values() if f is not None]
    chain = [m for m in cfg.modes if m != "adaptive" and any(r is not None and m in r.modes for r in records)]
    if not chain:  # no trained folder to follow: the chain's own setting
        chain = [params.sft.mode] if params.sft.mode in cfg.modes else [m for m in cfg.modes if m != "adaptive"]
        chain = chain or list(cfg.modes)
    out = {n: scored_modes(f, cfg.modes, "evaluate.modes", chain) for n, f in folders.items() if f is not None}
    return {n: out.get(n) or chain[:1] for n in folders}  # a baseline once: its answers ignore the mode


def scored_entry(model: str, modes: Sequence[str], mode: str) -> str:
    """The evaluate stage's name for ``model`` scored in ``mode`` (``modes``: its :func:`model_modes`): ``<model>``
    for the first, ``<model>@<mode>`` for each further one."""
    return model if mode == modes[0] else f"{model}@{mode}"
