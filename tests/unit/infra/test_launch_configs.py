"""Every shipped accelerate / DeepSpeed config loads in the libraries' own config classes."""

from __future__ import annotations

import json

import pytest
import yaml
from accelerate.commands.config.config_args import ClusterConfig

from autodrive_p3.config import load_params
from tests.factories import REPO_ROOT

ACCELERATE = sorted((REPO_ROOT / "infra" / "accelerate").glob("*.yaml"))
DEEPSPEED = sorted((REPO_ROOT / "infra" / "deepspeed").glob("*.json"))


def test_configs_are_shipped():
    assert {p.stem for p in ACCELERATE} >= {"cpu", "zero2", "zero3"}
    assert {p.stem for p in DEEPSPEED} >= {"zero2", "zero3"}


@pytest.mark.parametrize("path", ACCELERATE, ids=lambda p: p.stem)
def test_accelerate_config_loads(path):
    cfg = ClusterConfig.from_yaml_file(str(path))
    if cfg.distributed_type == "DEEPSPEED":
        ds_file = REPO_ROOT / cfg.deepspeed_config["deepspeed_config_file"]
        assert ds_file.is_file(), f"{path.name} points at a missing {ds_file}"
        stage = json.loads(ds_file.read_text())["zero_optimization"]["stage"]
        assert cfg.deepspeed_config["zero3_init_flag"] == (stage == 3)
    else:
        assert cfg.num_processes == 1 and cfg.use_cpu  # the CPU default: one process, no DeepSpeed
    assert yaml.safe_load(path.read_text())  # plain YAML, no tags


@pytest.mark.parametrize("path", DEEPSPEED, ids=lambda p: p.stem)
def test_deepspeed_config_fills_from_the_sft_params(path):
    from deepspeed.runtime.zero.config import DeepSpeedZeroConfig
    from transformers.integrations.deepspeed import HfTrainerDeepSpeedConfig
    from trl import SFTConfig

    raw = json.loads(path.read_text())
    zero = DeepSpeedZeroConfig(**{k: v for k, v in raw["zero_optimization"].items() if v != "auto"})
    assert zero.stage == int(path.stem[-1])
    hf = HfTrainerDeepSpeedConfig(raw)
    args = SFTConfig(output_dir="/tmp/unused", report_to=[], **load_params().sft.trainer)
    hf.trainer_config_process(args)
    assert hf.get_value("train_micro_batch_size_per_gpu") == args.per_device_train_batch_size
    assert hf.get_value("gradient_clipping") == args.max_grad_norm
    assert hf.is_zero3() == (zero.stage == 3)
