"""``launch.close_process_group``: the training stages end the process group a multi-process launch opened before
their interpreter exits (a rank left to the teardown aborted once in three two-rank ZeRO-3 runs); a plain single
process has none, and then nothing happens."""

from __future__ import annotations

import ast
from pathlib import Path

import torch.distributed as dist

from autodrive_p3.launch import close_process_group

ROOT = Path(__file__).resolve().parents[2]


def test_an_open_group_is_destroyed(tmp_path):
    dist.init_process_group("gloo", init_method=f"file://{tmp_path / 'store'}", rank=0, world_size=1)
    assert dist.is_initialized()
    try:
        close_process_group()
        assert not dist.is_initialized()
    finally:
        if dist.is_initialized():  # the assertion failed: leave no group to the next test
            dist.destroy_process_group()


def test_without_a_group_it_does_nothing():
    assert not dist.is_initialized()
    close_process_group()
    assert not dist.is_initialized()


def test_the_launched_stages_close_their_group_even_when_they_fail():
    """sft and grpo (the stages a multi-process launch runs) call it in a ``finally`` around their entry point."""
    for name in ("sft", "grpo"):
        tree = ast.parse((ROOT / "stages" / f"{name}.py").read_text())
        entry = next(n for n in tree.body if isinstance(n, ast.If) and "__main__" in ast.unparse(n.test))
        tries = [n for n in ast.walk(entry) if isinstance(n, ast.Try)]
        assert tries, f"stages/{name}.py: its __main__ block has no try/finally"
        assert any("close_process_group()" in ast.unparse(s) for t in tries for s in t.finalbody), name
