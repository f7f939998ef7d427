"""Domain types shared by every stage: one P3 sample, its key objects, trajectories.

Every type states shape, unit and frame, and checks them in ``__post_init__``. A :class:`Sample` is one row of the
Parquet files under ``data/``; :meth:`Sample.to_row` gives the plain dict whose keys reach TRL reward functions as
keyword columns.

Frames (see :mod:`autodrive_p3.frames`): the *answer frame* is the paper's: x to the right, y forward, metres,
relative to the current pose. For nuScenes it is the current LIDAR_TOP frame; for NAVSIM it is the rear-axle frame
rotated so that x points right. Headings are radians, 0 = straight ahead, positive = to the left (counter-clockwise
seen from above), which is the same number in every one of these frames.

Example:
    >>> ko = KeyObject(label="car", bbox_2d=(10.0, 20.0, 50.0, 60.0), action="stop", distance=12.5)
    >>> ko.bbox_2d
    (10.0, 20.0, 50.0, 60.0)
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal

SCHEMA_VERSION = "p3-sample/1"

SOURCES = ("nuscenes", "navsim")
SPLITS = ("train", "val", "test")
COMMANDS = ("left", "right", "straight", "stop")
ACTIONS = ("stop", "straight", "left", "right")
CLASSES = ("car", "bus", "truck", "bicycle", "pedestrian", "motorcycle")

# Future and history lengths per source, at 0.5 s (paper, Table "Experimental setup").
HORIZON = {"nuscenes": 6, "navsim": 8}
HISTORY = {"nuscenes": 6, "navsim": 4}
STEP_S = 0.5

Source = Literal["nuscenes", "navsim"]
Command = Literal["left", "right", "straight", "stop"]
Action = Literal["stop", "straight", "left", "right"]


def _check_points(name: str, points: Any, n: int | None, dim: int = 2) -> tuple[tuple[float, ...], ...]:
    pts = tuple(tuple(float(c) for c in p) for p in points)
    if n is not None and len(pts) != n:
        raise ValueError(f"{name}: expected {n} points, got {len(pts)}")
    for i, p in enumerate(pts):
        if len(p) != dim:
            raise ValueError(f"{name}[{i}]: expected {dim} coordinates, got {len(p)}")
        if not all(math.isfinite(c) for c in p):
            raise ValueError(f"{name}[{i}]: non-finite coordinate {p}")
    return pts


@dataclass(frozen=True)
class KeyObject:
    """A key object: class, 2D box in the sample's image coordinate space (pixels), future action, distance (m)."""

    label: str
    bbox_2d: tuple[float, float, float, float]
    action: str
    distance: float = float("nan")

    def __post_init__(self) -> None:
        if self.label not in CLASSES:
            raise ValueError(f"label: {self.label!r} is not one of {CLASSES}")
        if self.action not in ACTIONS:
            raise ValueError(f"action: {self.action!r} is not one of {ACTIONS}")
        box = tuple(float(v) for v in self.bbox_2d)
        if len(box) != 4:
            raise ValueError(f"bbox_2d: expected [x1, y1, x2, y2], got {self.bbox_2d!r}")
        if not (box[2] > box[0] and box[3] > box[1]):
            raise ValueError(f"bbox_2d: expected x2 > x1 and y2 > y1, got {box}")
        object.__setattr__(self, "bbox_2d", box)
        object.__setattr__(self, "distance", float(self.distance))


@dataclass(frozen=True)
class Trajectory:
    """Waypoints ``points`` float[T, 2] (x, y in metres) every ``dt_s`` seconds, in ``frame``; optional headings."""

    points: tuple[tuple[float, float], ...]
    dt_s: float = STEP_S
    frame: Literal["answer", "navsim_ego", "global"] = "answer"
    headings: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "points", _check_points("points", self.points, None))
        object.__setattr__(self, "headings", tuple(float(h) for h in self.headings))
        if self.headings and len(self.headings) != len(self.points):
            raise ValueError(f"headings: expected {len(self.points)} values, got {len(self.headings)}")
        if self.dt_s <= 0:
            raise ValueError(f"dt_s must be > 0, got {self.dt_s}")


@dataclass(frozen=True)
class Sample:
    """One P3 sample. ``history`` and ``future`` are in the answer frame; ``frames`` oldest first."""

    sample_id: str
    source: str
    split: str
    scene: str
    frames: tuple[str, ...]
    image_size: tuple[int, int]  # [W, H] of the pixel space the boxes live in
    speed: float  # m/s
    history: tuple[tuple[float, float], ...]
    command: str
    future: tuple[tuple[float, float], ...]
    key_objects: tuple[KeyObject, ...] = ()
    ego_status: tuple[float, ...] = ()  # NAVSIM: vx, vy, ax, ay (ego frame, m/s, m/s^2); empty for nuScenes
    future_heading: tuple[float, ...] = ()  # NAVSIM: heading of each future pose (rad); empty for nuScenes
    think_perception: str = ""
    think_prediction: str = ""
    think_planning: str = ""
    metric_ref: str = ""  # nuScenes: occupancy record id; NAVSIM: metric case token
    schema: str = field(default=SCHEMA_VERSION)

    def __post_init__(self) -> None:
        if self.schema != SCHEMA_VERSION:
            raise ValueError(f"schema: expected {SCHEMA_VERSION!r}, got {self.schema!r}")
        if self.source not in SOURCES:
            raise ValueError(f"source: {self.source!r} is not one of {SOURCES}")
        if self.split not in SPLITS:
            raise ValueError(f"split: {self.split!r} is not one of {SPLITS}")
        if self.command not in COMMANDS:
            raise ValueError(f"command: {self.command!r} is not one of {COMMANDS}")
        if not self.frames:
            raise ValueError("frames: at least one frame is required")
        object.__setattr__(self, "frames", tuple(str(f) for f in self.frames))
        size = tuple(int(v) for v in self.image_size)
        if len(size) != 2 or min(size) <= 0:
            raise ValueError(f"image_size: expected [W, H] > 0, got {self.image_size!r}")
        object.__setattr__(self, "image_size", size)
        object.__setattr__(self, "speed", float(self.speed))
        object.__setattr__(self, "history", _check_points("history", self.history, None))
        object.__setattr__(self, "future", _check_points("future", self.future, HORIZON[self.source]))
        objs = tuple(o if isinstance(o, KeyObject) else KeyObject(**o) for o in self.key_objects)
        object.__setattr__(self, "key_objects", objs)
        object.__setattr__(self, "ego_status", tuple(float(v) for v in self.ego_status))
        if self.source == "navsim" and len(self.ego_status) != 4:
            raise ValueError(f"ego_status: NAVSIM needs [vx, vy, ax, ay], got {self.ego_status!r}")
        object.__setattr__(self, "future_heading", tuple(float(v) for v in self.future_heading))
        if self.future_heading and len(self.future_heading) != len(self.future):
            raise ValueError(f"future_heading: expected {len(self.future)} values, got {len(self.future_heading)}")

    def without_history(self) -> Sample:
        """This sample with an empty history trajectory: the prompt of the no_history ablation ("... is []."), which
        GRPO trains on, evaluation and the closed loop answer, and SFT's ``history_dropout`` shows."""
        return replace(self, history=())

    def to_row(self) -> dict[str, Any]:
        """A plain dict of lists and scalars (Parquet / HF datasets / TRL reward columns)."""
        row = asdict(self)
        row["frames"] = list(self.frames)
        row["image_size"] = list(self.image_size)
        row["history"] = [list(p) for p in self.history]
        row["future"] = [list(p) for p in self.future]
        row["key_objects"] = [{**asdict(o), "bbox_2d": list(o.bbox_2d)} for o in self.key_objects]
        row["ego_status"] = list(self.ego_status)
        row["future_heading"] = list(self.future_heading)
        return row

    @classmethod
    def from_row(cls, row: dict[str, Any]) -> Sample:
        return cls(**{k: row[k] for k in cls.__dataclass_fields__ if k in row})
