"""Whole-source builds shared by the ``build_data`` stage and the ``autodrive-p3 build`` commands.

Each writes ``samples.parquet`` (store schema), the nuScenes ``occupancy.parquet`` and a ``frames/`` folder, and
returns the build counters. Frames of an earlier build in the same folder are removed first, so the folder holds
exactly what the samples reference.
"""

from __future__ import annotations

import dataclasses
import hashlib
import shutil
from collections.abc import Callable
from pathlib import Path

from autodrive_p3.config import BuildDataConfig
from autodrive_p3.data.common import Build, Rules
from autodrive_p3.data.navsim import build_navsim
from autodrive_p3.data.nuscenes import build_nuscenes
from autodrive_p3.data.occupancy import write_occupancy
from autodrive_p3.data.store import write_samples
from autodrive_p3.types import Sample

Progress = Callable[[int, int], None]


def rules_from(cfg: BuildDataConfig) -> Rules:
    return Rules(command=cfg.command, keyobjects=cfg.keyobjects, action=cfg.action, jpeg_quality=cfg.jpeg_quality)


def hold_out_val(samples: list[Sample], fraction: float, seed: int) -> list[Sample]:
    """``samples`` with ``round(fraction x train scenes)`` whole train scenes relabelled as split ``val``.

    Whole scenes (nuScenes scenes, NAVSIM logs) move, never single frames: neighbouring key frames of one scene are
    near duplicates, so a frame-level split would leak. Which scenes is a seeded hash of the scene name: the same
    for any build order, and disjoint from test by construction (only train scenes move).

    >>> s = [Sample(sample_id=str(i), source="nuscenes", split="train", scene=f"scene-{i // 2}", frames=("f.jpg",),
    ...             image_size=(448, 252), speed=1.0, history=[(0, -1)] * 6, command="straight",
    ...             future=[(0, 1)] * 6) for i in range(8)]
    >>> [x.split for x in hold_out_val(s, 0.25, seed=0)].count("val")
    2
    """
    scenes = sorted({s.scene for s in samples if s.split == "train"})
    n_val = round(fraction * len(scenes))
    if n_val == 0:
        return samples
    ranked = sorted(scenes, key=lambda name: hashlib.sha256(f"{seed}:{name}".encode()).hexdigest())
    val = set(ranked[:n_val])
    return [dataclasses.replace(s, split="val") if s.split == "train" and s.scene in val else s for s in samples]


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
    val_fraction: float = 0.0,
    seed: int = 0,
) -> Build:
    """Build every ``{P3 split: devkit split}`` of a nuScenes dataroot into one samples file + its collision GT."""
    shutil.rmtree(frames_dir, ignore_errors=True)
    builds = [
        build_nuscenes(dataroot, version, s, frames_dir, rules, label, progress, workers)
        for label, s in splits.items()
    ]
    build = _merge(builds)
    build.samples = hold_out_val(build.samples, val_fraction, seed)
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
    val_fraction: float = 0.0,
    seed: int = 0,
) -> Build:
    """Build every ``{P3 split: navsim_logs folder}`` of a NAVSIM root into one samples file."""
    shutil.rmtree(frames_dir, ignore_errors=True)
    builds = [
        build_navsim(root, s, frames_dir, rules, label, frame_interval, large_vehicle_length_m, progress)
        for label, s in splits.items()
    ]
    build = _merge(builds)
    build.samples = hold_out_val(build.samples, val_fraction, seed)
    write_samples(build.samples, samples_path)
    return build
