"""The training stages under a multi-process launch: rank 0 resets the checkpoint folder before the others look.

A two-machine CPU launch of today's stages (``accelerate launch --num_machines 2``, DeepSpeed ZeRO-3) died with
``FileExistsError: models/sft-checkpoints`` on rank 0: every rank reset the folder at once. The real launch is in
tests/e2e/test_distributed.py (slow tier); this checks the ordering in one process, with the rank set as a
launcher sets it.
"""

from __future__ import annotations

import contextlib
import dataclasses

import pytest

from autodrive_p3.policy.tiny import save_tiny
from stages import grpo, sft
from tests.factories import tmp_params, write_fixture


class Stop(Exception):
    pass


def _record(monkeypatch, module, config_cls):
    events = []

    @contextlib.contextmanager
    def first(self, local=True, desc="work"):
        events.append(("enter", local))
        yield
        events.append(("exit", local))

    def resume_point(*_):
        events.append(("resume_point", None))
        raise Stop  # what follows needs a process group

    monkeypatch.setattr(config_cls, "main_process_first", first)
    for lib in ("sft", "grpo"):  # no gloo group here: one process plays the replica
        monkeypatch.setattr(f"autodrive_p3.training.{lib}.process_group_settings", lambda: {})
    monkeypatch.setattr(module, "resume_point", resume_point)
    return events


@pytest.mark.parametrize("stage", ["sft", "grpo"])
def test_checkpoint_folder_is_reset_by_the_main_process_first(stage, tmp_path, monkeypatch):
    import trl

    params = tmp_params(tmp_path, monkeypatch)
    params = dataclasses.replace(
        params,
        sft=dataclasses.replace(
            params.sft, sources=("nuscenes",), text_warmup=dataclasses.replace(params.sft.text_warmup, steps=0)
        ),
        grpo=dataclasses.replace(params.grpo, sources=("nuscenes",), eval_samples=0),
    )
    write_fixture(tmp_path, n_train=2, n_test=1)
    model_dir = tmp_path / "models" / ("base" if stage == "sft" else "sft")
    save_tiny(model_dir, ["left", "right"] * 5, params.model.tiny, seed=0)
    monkeypatch.setenv("RANK", "1")  # a replica of a two-process launch
    monkeypatch.setenv("WORLD_SIZE", "2")
    module, config = (sft, trl.SFTConfig) if stage == "sft" else (grpo, trl.GRPOConfig)
    events = _record(monkeypatch, module, config)
    with pytest.raises(Stop):
        module.main(params)
    # the replica waits for the main process of the whole launch (shared storage), then reads the folder
    assert events == [("enter", False), ("resume_point", None)]
