"""``launch.close_process_group``: the training stages end the process group a multi-process launch opened before
their interpreter exits (a rank left to the teardown aborted once in three two-rank ZeRO-3 runs); a plain single
process has none, and then nothing happens. That every launched stage calls it: tests/test_wiring.py."""

from __future__ import annotations

import torch.distributed as dist

from autodrive_p3.launch import close_process_group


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
