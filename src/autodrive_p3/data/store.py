"""Parquet store of P3 samples (one row per :class:`~autodrive_p3.types.Sample`), schema-versioned.

The file's key-value metadata carries ``p3_schema`` so a reader refuses a file written under another schema with
a clear error instead of failing later on a missing column. Writes are atomic (temp file + rename), so an
interrupted stage never leaves half a file where a good one was.

Example:
    >>> import tempfile, pathlib
    >>> from autodrive_p3.types import Sample
    >>> s = Sample(sample_id="a", source="nuscenes", split="train", scene="scene-0001", frames=("f.jpg",),
    ...            image_size=(448, 252), speed=3.0, history=[(0, -1)] * 6, command="straight",
    ...            future=[(0, 1)] * 6)
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "s.parquet"
    >>> write_samples([s], path)
    >>> read_samples(path)[0] == s
    True
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from autodrive_p3.atomic import atomic_path
from autodrive_p3.types import SCHEMA_VERSION, Sample

_POINTS = pa.list_(pa.list_(pa.float64()))
ARROW_SCHEMA = pa.schema(
    [
        ("sample_id", pa.string()),
        ("source", pa.string()),
        ("split", pa.string()),
        ("scene", pa.string()),
        ("frames", pa.list_(pa.string())),
        ("image_size", pa.list_(pa.int64())),
        ("speed", pa.float64()),
        ("history", _POINTS),
        ("command", pa.string()),
        ("future", _POINTS),
        (
            "key_objects",
            pa.list_(
                pa.struct(
                    [
                        ("label", pa.string()),
                        ("bbox_2d", pa.list_(pa.float64())),
                        ("action", pa.string()),
                        ("distance", pa.float64()),
                    ]
                )
            ),
        ),
        ("ego_status", pa.list_(pa.float64())),
        ("future_heading", pa.list_(pa.float64())),
        ("think_perception", pa.string()),
        ("think_prediction", pa.string()),
        ("think_planning", pa.string()),
        ("metric_ref", pa.string()),
        ("schema", pa.string()),
    ],
    metadata={"p3_schema": SCHEMA_VERSION},
)


class StoreError(ValueError):
    """A samples file is missing, of another schema, or has a bad row; the message names the file."""


def samples_table(samples: Iterable[Sample]) -> pa.Table:
    return pa.Table.from_pylist([s.to_row() for s in samples], schema=ARROW_SCHEMA)


def write_table(table: pa.Table, path: str | Path) -> None:
    """Atomically write ``table`` to ``path`` (parent folders created)."""
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def write_samples(samples: Iterable[Sample], path: str | Path) -> None:
    write_table(samples_table(samples), path)


def read_table(path: str | Path) -> pa.Table:
    """Read a samples file and check its schema version and columns."""
    path = Path(path)
    if not path.exists():
        raise StoreError(f"{path}: samples file not found")
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as e:
        raise StoreError(f"{path}: not a readable Parquet file ({e})") from e
    found = (table.schema.metadata or {}).get(b"p3_schema", b"").decode()
    if found != SCHEMA_VERSION:
        raise StoreError(f"{path}: schema {found or '(none)'!r}, expected {SCHEMA_VERSION!r}")
    missing = [n for n in ARROW_SCHEMA.names if n not in table.column_names]
    if missing:
        raise StoreError(f"{path}: missing columns {missing}")
    return table


def read_samples(path: str | Path) -> list[Sample]:
    """All samples of a file, each re-validated; a bad row raises naming the file, the row and the field."""
    rows = read_table(path).to_pylist()
    out = []
    for i, row in enumerate(rows):
        try:
            out.append(Sample.from_row(row))
        except (ValueError, TypeError) as e:
            raise StoreError(f"{path}: row {i} ({row.get('sample_id')}): {e}") from None
    return out
