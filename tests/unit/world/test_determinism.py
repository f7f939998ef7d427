"""Same seed, same bytes; another seed, another world."""

from __future__ import annotations

import hashlib

import numpy as np

from autodrive_p3.world.build import build_world
from autodrive_p3.world.scenario import generate_scene
from autodrive_p3.world.sim import simulate


def _digest(root) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*"))
            if p.is_file()}  # fmt: skip


def test_same_seed_same_bytes(tiny_world, tiny_cfg, tmp_path):
    root, _ = tiny_world
    build_world(tiny_cfg, 0, tmp_path / "again")
    assert _digest(root) == _digest(tmp_path / "again")


def test_other_seed_other_scene(tiny_cfg):
    a, b = (simulate(generate_scene(tiny_cfg.nuscenes, "nuscenes", seed, 0, "s")) for seed in (0, 1))
    assert a.pose.shape != b.pose.shape or not np.allclose(a.pose, b.pose)
