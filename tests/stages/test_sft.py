"""sft stage on fixture data: trains, saves a loadable folder, logs curves and registers a model version."""

from __future__ import annotations

import dataclasses
import json

import mlflow

from autodrive_p3.policy.model import load_policy
from autodrive_p3.policy.trained_mode import read_trained_mode
from autodrive_p3.tracking import split_timings
from autodrive_p3.training.sft import drops_history
from stages import base_model, sft
from tests.factories import tmp_params, write_fixture


def test_sft_stage(tmp_path, monkeypatch):
    params = tmp_params(tmp_path, monkeypatch)
    trainer = {**params.sft.trainer, "max_steps": 3, "per_device_train_batch_size": 2}
    warmup = dataclasses.replace(params.sft.text_warmup, steps=2, batch_size=4)
    params = dataclasses.replace(params, sft=dataclasses.replace(params.sft, trainer=trainer, text_warmup=warmup))
    write_fixture(tmp_path, n_train=3, n_test=1)
    base_model.main(params)
    metrics = sft.main(params)
    assert metrics["steps"] == 3 and metrics["samples"] == 6 and metrics["resumed_from_step"] == 0
    assert metrics["warmup_steps"] == 2
    assert json.loads((tmp_path / "reports" / "sft" / "metrics.json").read_text()) == split_timings(metrics)[0]
    assert (tmp_path / "reports" / "sft" / "curve.csv").read_text().count("\n") == 1 + 3
    load_policy(tmp_path / "models" / "sft")
    assert read_trained_mode(tmp_path / "models" / "sft").modes == ("fast",)  # grpo / evaluate check it

    client = mlflow.MlflowClient(f"sqlite:///{tmp_path}/mlflow.db")
    run = client.search_runs(
        [client.get_experiment_by_name(params.tracking.experiment).experiment_id], "attributes.run_name = 'sft'"
    )[0]
    assert [m.step for m in client.get_metric_history(run.info.run_id, "loss")] == [1, 2, 3]
    assert len(client.get_metric_history(run.info.run_id, "learning_rate")) == 3
    assert [m.step for m in client.get_metric_history(run.info.run_id, "warmup/loss")] == [1, 2]
    assert run.data.params["sft.mode"] == "fast"
    version = client.get_model_version(params.tracking.registered_model, str(int(metrics["registered_version"])))
    assert version.run_id == run.info.run_id


def test_a_bad_setting_fails_before_the_checkpoints_are_touched(tmp_path, monkeypatch):
    import pytest

    from autodrive_p3.training.settings import SettingsError

    params = tmp_params(tmp_path, monkeypatch)
    write_fixture(tmp_path, n_train=1, n_test=1)
    ckpt = tmp_path / "models" / "sft-checkpoints" / "checkpoint-150"
    ckpt.mkdir(parents=True)
    for bad in ({"learnin_rate": 1e-3}, {"learning_rate": -1.0}, {"num_train_epochs": -6}):
        broken = dataclasses.replace(
            params, sft=dataclasses.replace(params.sft, trainer={**params.sft.trainer, **bad})
        )
        with pytest.raises(SettingsError, match=rf"params.yaml: sft.trainer.{next(iter(bad))}"):
            sft.main(broken)  # no base model here: it fails before loading one, and before any warm-up
        assert ckpt.is_dir()  # the checkpoints survive
    assert not (tmp_path / "reports" / "sft" / "metrics.json").exists()


def test_history_dropout_reaches_the_warmup_and_sft_alike(tmp_path, monkeypatch):
    import pytest

    params = tmp_params(tmp_path, monkeypatch)
    warmup = dataclasses.replace(params.sft.text_warmup, steps=2, batch_size=4)
    params = dataclasses.replace(params, sft=dataclasses.replace(params.sft, text_warmup=warmup, history_dropout=0.5))
    write_fixture(tmp_path, n_train=3, n_test=1)
    base_model.main(params)
    seen = {}

    class Stop(Exception):
        pass

    def warm(model, processor, samples, *args, **kwargs):
        seen["warmup"] = samples
        return []

    def trainer(model, processor, samples, *args, **kwargs):
        seen["sft"] = samples
        raise Stop

    monkeypatch.setattr(sft, "text_warmup", warm)
    monkeypatch.setattr(sft, "build_trainer", trainer)
    with pytest.raises(Stop):
        sft.main(params)
    assert seen["warmup"] == seen["sft"]
    dropped = [drops_history(s.sample_id, 0.5, params.common.seed) for s in seen["sft"]]
    assert any(dropped) and not all(dropped)
    assert [s.history == () for s in seen["sft"]] == dropped
