"""Build the whole synthetic world from a :class:`~autodrive_p3.config.WorldConfig`.

``build_nuscenes`` and ``build_navsim`` generate, simulate, render and write every scene, then replace the output
folder atomically (a half-built world never replaces a good one). Scene ``i`` depends only on ``(seed, source,
i)``, so the output is byte-identical for a seed whatever ``workers`` is.
"""

from __future__ import annotations

import dataclasses
import shutil
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from autodrive_p3.config import WorldConfig, WorldSourceConfig
from autodrive_p3.progress import bar
from autodrive_p3.world.camera import navsim_rig, nuscenes_front
from autodrive_p3.world.scenario import generate_scene
from autodrive_p3.world.sim import simulate
from autodrive_p3.world.stats import scene_stats, summarise

PAPER_SIZES = {"nuscenes": {"scenes": 850, "keyframes": 40}, "navsim": {"scenes": 1382, "keyframes": 97}}
PAPER_TEST_FRACTION = {"nuscenes": 150 / 850, "navsim": 136 / 1382}


def resolved(cfg: WorldConfig, source: str) -> WorldSourceConfig:
    """The source's config with ``scale: paper`` applied (sizes and test share of the paper's datasets)."""
    src: WorldSourceConfig = getattr(cfg, source)
    if cfg.scale == "paper":
        src = dataclasses.replace(src, **PAPER_SIZES[source], test_fraction=PAPER_TEST_FRACTION[source])
    return src


def split_counts(n: int, test_fraction: float) -> tuple[int, int]:
    """(train, test) scene counts; at least one test scene when there are two or more scenes.

    >>> split_counts(8, 0.25), split_counts(1, 0.25), split_counts(850, 150 / 850)
    ((6, 2), (1, 0), (700, 150))
    """
    n_test = int(round(n * test_fraction))
    if n >= 2:
        n_test = min(max(n_test, 1), n - 1)
    return n - n_test, n_test


def _replace_dir(tmp: Path, out: Path) -> None:
    old = out.with_name(out.name + ".old")
    if old.exists():
        shutil.rmtree(old)
    if out.exists():
        out.rename(old)
    tmp.rename(out)
    if old.exists():
        shutil.rmtree(old)


def _map(fn: Callable, jobs: list[tuple], workers: int, desc: str) -> list[Any]:
    """``fn(*job)`` of every job, in order (``workers`` processes), with a progress bar of scenes."""
    out = []
    with bar(desc, len(jobs), "scene") as b:
        if workers <= 1 or len(jobs) <= 1:
            for j in jobs:
                out.append(fn(*j))
                b.update(1)
            return out
        with ProcessPoolExecutor(workers) as ex:
            for r in ex.map(fn, *zip(*jobs, strict=True)):
                out.append(r)
                b.update(1)
    return out


def _nuscenes_job(tmp: str, cfg: WorldConfig, src: WorldSourceConfig, seed: int, index: int, name: str):
    from autodrive_p3.world.nuscenes_writer import write_scene

    scene = generate_scene(src, "nuscenes", seed, index, name)
    log = simulate(scene)
    rec = write_scene(Path(tmp), scene, log, name, index, seed, src.width, src.height, cfg.supersample,
                      cfg.jpeg_quality)  # fmt: skip
    stats = scene_stats(log, [nuscenes_front(src.width, src.height)], "nuscenes")
    return rec, {"intention": scene.intention, "cause": scene.cause, "frames": len(rec["sample"]), "stats": stats}


def build_nuscenes(cfg: WorldConfig, seed: int, out: Path) -> dict[str, float]:
    """Write the nuScenes dataroot ``out``; returns summary figures."""
    from autodrive_p3.world.nuscenes_writer import TABLES, scene_names, static_tables, write_tables

    t0 = time.perf_counter()
    src = resolved(cfg, "nuscenes")
    train, test = scene_names(*split_counts(src.scenes, src.test_fraction))
    names = train + test
    tmp = out.with_name(out.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    jobs = [(str(tmp), cfg, src, seed, i, n) for i, n in enumerate(names)]
    results = _map(_nuscenes_job, jobs, cfg.workers, "world nuscenes")
    records = {k: [] for k in TABLES}
    records.update(static_tables(seed))
    for rec, _ in results:
        for k, v in rec.items():
            records[k] += v
    write_tables(tmp, cfg.version, records, seed)
    _replace_dir(tmp, out)
    frames = sum(r["frames"] for _, r in results)
    return {
        "nuscenes_scenes": float(len(names)),
        "nuscenes_test_scenes": float(len(test)),
        "nuscenes_frames": float(frames),
        "nuscenes_annotations": float(len(records["sample_annotation"])),
        "nuscenes_build_s": time.perf_counter() - t0,
        **summarise("nuscenes", [r["stats"] for _, r in results]),
    }


def navsim_splits(n: int, test_fraction: float) -> list[str]:
    """Split of each log index: the last ``n_test`` logs are ``test``, the others ``trainval`` (OpenScene names).

    >>> navsim_splits(4, 0.25)
    ['trainval', 'trainval', 'trainval', 'test']
    """
    n_train, n_test = split_counts(n, test_fraction)
    return ["trainval"] * n_train + ["test"] * n_test


def _navsim_job(tmp: str, cfg: WorldConfig, src: WorldSourceConfig, seed: int, index: int, split: str):
    from autodrive_p3.world.navsim_writer import log_name_of, write_log

    scene = generate_scene(src, "navsim", seed, index, log_name_of(index))
    log = simulate(scene)
    frames, cases = write_log(Path(tmp), scene, log, index, split, seed, src.width, src.height, cfg.supersample,
                              cfg.jpeg_quality)  # fmt: skip
    stats = scene_stats(log, list(navsim_rig(src.width, src.height).values()), "navsim")
    return split, cases, {"intention": scene.intention, "frames": len(frames), "stats": stats}


def build_navsim(cfg: WorldConfig, seed: int, out: Path) -> dict[str, float]:
    """Write the NAVSIM root ``out`` (logs, camera blobs, metric cases); returns summary figures."""
    from autodrive_p3.world.navsim_writer import write_cases

    t0 = time.perf_counter()
    src = resolved(cfg, "navsim")
    splits = navsim_splits(src.scenes, src.test_fraction)
    tmp = out.with_name(out.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    jobs = [(str(tmp), cfg, src, seed, i, sp) for i, sp in enumerate(splits)]
    results = _map(_navsim_job, jobs, cfg.workers, "world navsim")
    for split in sorted(set(splits)):
        write_cases(tmp / "metric_cases" / f"{split}.jsonl", [c for sp, cs, _ in results if sp == split for c in cs])
    _replace_dir(tmp, out)
    return {
        "navsim_logs": float(len(splits)),
        "navsim_test_logs": float(splits.count("test")),
        "navsim_frames": float(sum(r["frames"] for _, _, r in results)),
        "navsim_metric_cases": float(sum(len(cs) for _, cs, _ in results)),
        "navsim_build_s": time.perf_counter() - t0,
        **summarise("navsim", [r["stats"] for _, _, r in results]),
    }


def build_world(cfg: WorldConfig, seed: int, out: Path) -> dict[str, float]:
    """Both datasets under ``out`` (``out/nuscenes``, ``out/navsim``); returns the summary figures."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    metrics = build_nuscenes(cfg, seed, out / "nuscenes")
    metrics.update(build_navsim(cfg, seed, out / "navsim"))
    metrics["build_s"] = time.perf_counter() - t0
    return metrics
