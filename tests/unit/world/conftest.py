"""A tiny world built once per test session (2 nuScenes scenes, 2 NAVSIM logs, 14 key frames, 160x90)."""

from __future__ import annotations

import dataclasses

import pytest

from autodrive_p3.config import load_params


def tiny_world_config(repo_root):
    cfg = load_params(repo_root / "params.yaml").world
    small = {"keyframes": 14, "width": 160, "height": 90}
    return dataclasses.replace(
        cfg,
        nuscenes=dataclasses.replace(cfg.nuscenes, scenes=2, test_fraction=0.5, **small),
        navsim=dataclasses.replace(cfg.navsim, scenes=2, test_fraction=0.5, **small),
    )


@pytest.fixture(scope="session")
def tiny_cfg(request):
    from pathlib import Path

    return tiny_world_config(Path(__file__).resolve().parents[3])


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory, tiny_cfg):
    from autodrive_p3.world.build import build_world

    out = tmp_path_factory.mktemp("world")
    metrics = build_world(tiny_cfg, 0, out)
    return out, metrics
