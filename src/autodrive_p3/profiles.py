"""Params profiles: a partial params.yaml whose keys override the embedded default.

A profile is applied through DVC's own override mechanism, so params.yaml stays the single source and every run
is a tracked experiment::

    dvc exp run $(autodrive-p3 profile infra/profiles/paper.yaml)

:func:`overrides` validates the merged result against the typed schema before printing anything, so a typo in a
profile fails here, naming the key, instead of halfway through a GPU job.

Example:
    >>> overrides({"sft": {"lr": 2e-5}})
    ['sft.lr=2e-05']
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

from autodrive_p3.config import PARAMS_FILE, ConfigError, Params, flatten, from_dict, read_yaml


def overrides(profile: dict[str, Any]) -> list[str]:
    """``-S`` values (``key=value``) for every leaf of ``profile``; lists and dicts as compact JSON (YAML flow)."""
    out = []
    for key, value in flatten(profile).items():
        if isinstance(value, list | dict | bool) or value is None:
            text = json.dumps(value, separators=(",", ":"))
        else:
            text = str(value)
        # The output is meant for `$(...)`, which splits on whitespace and does not re-read quotes.
        if any(c.isspace() for c in text):
            raise ConfigError(f"{key}: a profile value may not contain whitespace ({text!r})")
        out.append(f"{key}={text}")
    return out


def merge(base: dict[str, Any], profile: dict[str, Any], where: str = "") -> dict[str, Any]:
    """Deep-merge ``profile`` into a copy of ``base``; a key the base does not have is an error."""
    merged = copy.deepcopy(base)
    for k, v in profile.items():
        key = f"{where}.{k}" if where else k
        if k not in merged:
            raise ConfigError(f"{key}: unknown key (not in {PARAMS_FILE})")
        merged[k] = merge(merged[k], v, key) if isinstance(v, dict) and isinstance(merged[k], dict) else v
    return merged


def load_profile(path: str | Path, params_path: str | Path = PARAMS_FILE) -> dict[str, Any]:
    """Read a profile and check that params.yaml with it applied is still a valid :class:`Params`."""
    path = Path(path)
    profile = read_yaml(path.read_text()) or {}
    base = read_yaml(Path(params_path).read_text())
    try:
        from_dict(Params, merge(base, profile), "")
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
    return profile
