"""Training settings fail up front with params.yaml, the section and the key named (before anything is deleted)."""

from __future__ import annotations

import pytest

from autodrive_p3.config import load_params
from autodrive_p3.training.settings import SettingsError, checked_args
from autodrive_p3.training.sft import sft_args


def _check(**over):
    cfg = {**load_params().sft.trainer, **over}
    return checked_args(lambda: sft_args(cfg, "/tmp/unused", 0), "sft.trainer", cfg, rows=8)


@pytest.mark.parametrize(
    ("over", "message"),
    [
        ({"learnin_rate": 1e-3}, r"params.yaml: sft.trainer.learnin_rate: not a setting"),  # a typo
        ({"learning_rate": -1e-3}, r"params.yaml: sft.trainer.learning_rate: must be > 0"),  # fails late in TRL
        ({"num_train_epochs": -6}, r"params.yaml: sft.trainer.num_train_epochs: must be > 0"),  # 0 steps "succeed"
        ({"num_train_epochs": 0}, r"params.yaml: sft.trainer.num_train_epochs"),
        ({"max_steps": 0}, r"params.yaml: sft.trainer.max_steps: must be > 0"),
        ({"per_device_train_batch_size": 0}, r"params.yaml: sft.trainer.per_device_train_batch_size"),
        ({"lr_scheduler_type": "bogus"}, r"params.yaml: sft.trainer.lr_scheduler_type"),  # TRL's own check, named
    ],
)
def test_bad_settings_name_the_file_section_and_key(over, message):
    with pytest.raises(SettingsError, match=message):
        _check(**over)


def test_shipped_settings_pass():
    assert _check().learning_rate > 0


def test_grpo_settings_are_checked_with_the_variant(tmp_path):
    from autodrive_p3.training.grpo import grpo_args

    p = load_params()
    import dataclasses

    bad = dataclasses.replace(p, grpo=dataclasses.replace(p.grpo, trainer={**p.grpo.trainer, "betaa": 0.1}))
    with pytest.raises(SettingsError, match=r"params.yaml: grpo.trainer.betaa: not a setting"):
        checked_args(lambda: grpo_args(bad, "p3", tmp_path, [1.0] * 4, 1), "grpo.trainer", bad.grpo.trainer, 8)
