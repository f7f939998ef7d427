"""Same seed, same bytes; another seed, another world."""

from __future__ import annotations

import dataclasses
import hashlib

from autodrive_p3.world.build import build_world


def _digest(root) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*"))
            if p.is_file()}  # fmt: skip


def test_same_seed_same_bytes_other_seed_differs(tiny_world, tiny_cfg, tmp_path):
    root, _ = tiny_world
    small = dataclasses.replace(tiny_cfg)  # identical config, fresh output folder
    build_world(small, 0, tmp_path / "again")
    assert _digest(root) == _digest(tmp_path / "again")
    build_world(small, 1, tmp_path / "other")
    other = _digest(tmp_path / "other")
    assert set(other) != set(_digest(root)) or other != _digest(root)
