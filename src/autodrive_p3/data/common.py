"""What both source builders share: the labelling rules, the build result and the dataset error."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from autodrive_p3.config import ActionRule, CommandRule, KeyObjectRule
from autodrive_p3.types import Sample


class DatasetError(ValueError):
    """A dataset file is missing or malformed; the message names the file (and the record or field)."""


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
