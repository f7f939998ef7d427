"""base_model stage on fixture samples: the tiny folder appears, loads, and its metrics are written."""

from __future__ import annotations

import dataclasses
import json

import pytest

from autodrive_p3.policy.model import ModelFolderError, load_policy
from autodrive_p3.tracking import split_timings
from stages import base_model
from tests.factories import tmp_params, write_fixture


def test_tiny_base_model(tmp_path, monkeypatch):
    params = tmp_params(tmp_path, monkeypatch)
    write_fixture(tmp_path)
    metrics = base_model.main(params)
    model, processor = load_policy(tmp_path / "models" / "base")
    assert metrics["parameters"] == sum(p.numel() for p in model.parameters())
    assert metrics["corpus_texts"] == 2 * 2 * 4 * 2  # 2 sources x 4 train samples x 2 modes x (prompt, target)
    assert json.loads((tmp_path / "reports" / "base_model" / "metrics.json").read_text()) == pytest.approx(
        split_timings(metrics)[0]
    )


def test_local_folder_is_checked_and_linked(tmp_path, monkeypatch):
    write_fixture(tmp_path)
    params = tmp_params(tmp_path, monkeypatch)
    base_model.main(params)
    ckpt = tmp_path / "ckpt"
    (tmp_path / "models" / "base").rename(ckpt)
    local = tmp_params(tmp_path, monkeypatch, model=dataclasses.replace(params.model, base=str(ckpt)))
    base_model.main(local)
    assert (tmp_path / "models" / "base" / "model.safetensors").resolve() == (ckpt / "model.safetensors")
    bad = tmp_params(tmp_path, monkeypatch, model=dataclasses.replace(params.model, base=str(tmp_path / "none")))
    with pytest.raises(ModelFolderError, match="config.json: not found"):
        base_model.main(bad)
    assert (tmp_path / "models" / "base" / "config.json").exists()  # the previous folder survives a failed run
