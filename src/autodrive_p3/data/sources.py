"""Where a benchmark's P3 samples live, and reading one split of them for a thinking mode.

``fast`` mode needs only labels (``data/p3/<source>/samples.parquet``, written by build_data); ``detailed`` mode
needs the chains of thought (``data/p3/<source>/cot.parquet``, same schema, written by the cot stage); so does
``adaptive`` mode (its answers may reason).

Example:
    >>> samples_file("data", "nuscenes", "fast").as_posix()
    'data/p3/nuscenes/samples.parquet'
    >>> samples_file("data", "navsim", "detailed").as_posix()
    'data/p3/navsim/cot.parquet'
"""

from __future__ import annotations

from pathlib import Path

from autodrive_p3.data.store import read_samples
from autodrive_p3.types import SOURCES, Sample

FILES = {"fast": "samples.parquet", "detailed": "cot.parquet", "adaptive": "cot.parquet"}


def samples_file(data_dir: str | Path, source: str, mode: str) -> Path:
    if source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
    if mode not in FILES:
        raise ValueError(f"mode must be one of {tuple(FILES)}, got {mode!r}")
    return Path(data_dir) / "p3" / source / FILES[mode]


def read_split(data_dir: str | Path, source: str, split: str, mode: str, limit: int = 0) -> list[Sample]:
    """Samples of ``split`` in file order (the first ``limit`` if ``limit`` > 0)."""
    out = [s for s in read_samples(samples_file(data_dir, source, mode)) if s.split == split]
    return out[:limit] if limit > 0 else out
