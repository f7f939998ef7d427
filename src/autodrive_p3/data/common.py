"""What both source builders share: the labelling rules, the build result and the dataset error."""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from autodrive_p3.config import ActionRule, CommandRule, KeyObjectRule
from autodrive_p3.types import Sample


class DatasetError(ValueError):
    """A dataset file is missing or malformed; the message names the file (and the record or field)."""


_FILE_TOKEN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


def file_token(token: Any, where: str) -> str:
    """``token`` as a file-name stem for a written frame: letters, digits, ``_ . -`` only, no ``..``.

    A token from a dataset becomes ``<frames_dir>/<token>.jpg``; ``../x`` would write outside the folder.

    >>> file_token("a1b2-c3", "log.pkl: frame 0")
    'a1b2-c3'
    >>> file_token("../../etc/x", "log.pkl: frame 0")
    Traceback (most recent call last):
    ...
    autodrive_p3.data.common.DatasetError: log.pkl: frame 0: token '../../etc/x' is not a plain file name
    """
    text = str(token)
    if not _FILE_TOKEN.fullmatch(text) or ".." in text:
        raise DatasetError(f"{where}: token {text!r} is not a plain file name")
    return text


def inside(root: str | Path, rel: Any, where: str) -> Path:
    """``root / rel`` for a path read from a dataset, which must be relative and stay under ``root``.

    The check is lexical (``..`` components), so dataset files that are symlinks (DVC caches, links to a shared
    copy) still load.

    >>> inside("blobs", "cam/a.jpg", "f: cams.CAM_F0.data_path").as_posix()
    'blobs/cam/a.jpg'
    >>> inside("blobs", "/etc/passwd", "f: data_path")
    Traceback (most recent call last):
    ...
    autodrive_p3.data.common.DatasetError: f: data_path: '/etc/passwd' is absolute; dataset paths are relative to blobs
    """
    text = str(rel)
    if os.path.isabs(text) or PurePosixPath(text).is_absolute() or re.match(r"[A-Za-z]:[\\/]", text):
        raise DatasetError(f"{where}: {text!r} is absolute; dataset paths are relative to {root}")
    norm = os.path.normpath(text.replace("\\", "/"))
    if norm == ".." or norm.startswith("../") or not text.strip():
        raise DatasetError(f"{where}: {text!r} leaves the dataset root {root}")
    return Path(root) / norm


def field_of(record: Any, key: str, where: str) -> Any:
    """``record[key]``, or a DatasetError naming ``where`` (file and record) and the field."""
    if not isinstance(record, dict) or key not in record:
        raise DatasetError(f"{where}: missing field {key!r}")
    return record[key]


def finite_vector(record: Any, key: str, size: int, where: str) -> list[float]:
    """``record[key]`` as ``size`` finite floats, or a DatasetError naming the record and the field."""
    value = field_of(record, key, where)
    try:
        out = [float(v) for v in value]
    except (TypeError, ValueError):
        raise DatasetError(f"{where}: field {key!r} is not a list of numbers ({value!r})"[:200]) from None
    if len(out) != size or not all(map(math.isfinite, out)):
        raise DatasetError(f"{where}: field {key!r} must be {size} finite numbers, got {out}")
    return out


@dataclass(frozen=True)
class Rules:
    """Everything a source builder needs besides the paths (filled from ``build_data`` params)."""

    command: CommandRule
    keyobjects: KeyObjectRule
    action: ActionRule
    jpeg_quality: int = 90


@dataclass
class Build:
    """What a builder returns: the samples, the collision GT rows (nuScenes) and counters for the report."""

    samples: list[Sample] = field(default_factory=list)
    occupancy: list[dict[str, Any]] = field(default_factory=list)
    stats: dict[str, float] = field(default_factory=dict)

    def count(self, key: str, n: float = 1) -> None:
        self.stats[key] = self.stats.get(key, 0) + n
