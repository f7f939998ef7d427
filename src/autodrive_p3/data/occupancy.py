"""nuScenes collision ground truth: ``occupancy.parquet``, one row per sample (contract in HELPERS.md).

Columns: ``metric_ref`` (the sample token), ``valid`` (6 bools: future key frame t = 1..6 exists in the scene) and
``boxes`` (future boxes only, t = 1..6, centre x, y and yaw in the *current* LIDAR_TOP frame (x right, y forward,
yaw CCW from +x), length along the heading, width, full nuScenes category, ST-P3's ``seen`` flag). The metric
(``metrics.open_loop``) rasterises these per protocol: ST-P3 keeps ``vehicle.*`` + ``human.*`` seen instances,
UniAD the vehicle detection classes. The file metadata carries ``p3_schema = p3-occupancy/1``.

Example:
    >>> import tempfile, pathlib
    >>> row = {"metric_ref": "tok", "valid": [True] * 6, "boxes": [{"step": 1, "x": 1.0, "y": 8.0, "yaw": 0.1,
    ...        "length": 4.5, "width": 1.9, "category": "vehicle.car", "seen": True}]}
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "occupancy.parquet"
    >>> write_occupancy([row], path)
    >>> read_occupancy(path)[0]["boxes"][0]["category"]
    'vehicle.car'
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from autodrive_p3.data.store import StoreError, write_table

OCCUPANCY_SCHEMA_VERSION = "p3-occupancy/1"
BOX = pa.struct(
    [
        ("step", pa.int32()),
        ("x", pa.float64()),
        ("y", pa.float64()),
        ("yaw", pa.float64()),
        ("length", pa.float64()),
        ("width", pa.float64()),
        ("category", pa.string()),
        ("seen", pa.bool_()),
    ]
)
OCCUPANCY_SCHEMA = pa.schema(
    [("metric_ref", pa.string()), ("valid", pa.list_(pa.bool_())), ("boxes", pa.list_(BOX))],
    metadata={"p3_schema": OCCUPANCY_SCHEMA_VERSION},
)


def write_occupancy(rows: Iterable[dict[str, Any]], path: str | Path) -> None:
    """Atomically write collision GT rows."""
    write_table(pa.Table.from_pylist(list(rows), schema=OCCUPANCY_SCHEMA), path)


def read_occupancy(path: str | Path) -> list[dict[str, Any]]:
    """All rows, after checking the schema version (a wrong file raises naming it)."""
    path = Path(path)
    if not path.exists():
        raise StoreError(f"{path}: occupancy file not found")
    table = pq.read_table(path)
    found = (table.schema.metadata or {}).get(b"p3_schema", b"").decode()
    if found != OCCUPANCY_SCHEMA_VERSION:
        raise StoreError(f"{path}: schema {found or '(none)'!r}, expected {OCCUPANCY_SCHEMA_VERSION!r}")
    return table.to_pylist()
