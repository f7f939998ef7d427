"""Whole-source builds shared by the ``build_data`` stage and the ``autodrive-p3 build`` commands.

Each writes ``samples.parquet`` (store schema), the nuScenes ``occupancy.parquet`` and a ``frames/`` folder, and
returns the build counters. Frames of an earlier build in the same folder are removed first, so the folder holds
exactly what the samples reference.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

from autodrive_p3.config import BuildDataConfig
from autodrive_p3.data.navsim import build_navsim
from autodrive_p3.data.common import Build, Rules
from autodrive_p3.data.nuscenes import build_nuscenes
from autodrive_p3.data.occupancy import write_occupancy
from autodrive_p3.data.store import write_samples

Progress = Callable[[int, int], None]


def rules_from(cfg: BuildDataConfig) -> Rules:
    return Rules(command=cfg.command, keyobjects=cfg.keyobjects, action=cfg.action, jpeg_quality=cfg.jpeg_quality)


def _merge(builds: list[Build]) -> Build:
    out = Build()
    for b in builds:
        out.samples += b.samples
        out.occupancy += b.occupancy
        for k, v in b.stats.items():
            out.count(k, v)
    return out


def nuscenes_to_files(
    dataroot: str | Path,
    version: str,
    splits: dict[str, str],
    samples_path: str | Path,
    occupancy_path: str | Path,
    frames_dir: str | Path,
    rules: Rules,
    progress: Progress | None = None,
    workers: int = 1,
) -> Build:
    """Build every ``{P3 split: devkit split}`` of a nuScenes dataroot into one samples file + its collision GT."""
    shutil.rmtree(frames_dir, ignore_errors=True)
    builds = [
        build_nuscenes(dataroot, version, s, frames_dir, rules, label, progress, workers) for label, s in splits.items()
    ]
    build = _merge(builds)
    write_samples(build.samples, samples_path)
    write_occupancy(build.occupancy, occupancy_path)
    return build


def navsim_to_files(
    root: str | Path,
    splits: dict[str, str],
    samples_path: str | Path,
    frames_dir: str | Path,
    rules: Rules,
    frame_interval: int = 1,
    large_vehicle_length_m: float = 6.5,
    progress: Progress | None = None,
) -> Build:
    """Build every ``{P3 split: navsim_logs folder}`` of a NAVSIM root into one samples file."""
    shutil.rmtree(frames_dir, ignore_errors=True)
    builds = [
        build_navsim(root, s, frames_dir, rules, label, frame_interval, large_vehicle_length_m, progress)
        for label, s in splits.items()
    ]
    build = _merge(builds)
    write_samples(build.samples, samples_path)
    return build
