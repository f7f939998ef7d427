"""stages/adaptive.py on tiny fixture data: warm start on both formats, adaptive GRPO, resume, early refusals; then
the evaluate stage scores the folder in adaptive mode with its think fraction and a runtime row."""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil

import mlflow
import pytest

from autodrive_p3.data.store import read_samples, write_samples
from autodrive_p3.policy.model import load_policy
from autodrive_p3.policy.trained_mode import ModeMismatchError, read_trained_mode, write_trained_mode
from autodrive_p3.training.settings import SettingsError
from stages import adaptive, base_model
from tests.factories import tmp_params, write_eval_fixture, write_fixture

SFT = {"max_steps": 2, "save_steps": 1, "per_device_train_batch_size": 2}
# one prompt x 4 completions per step; 8 tokens keep the rollouts short (none parses: the plumbing, not the choice)
GRPO = {"max_steps": 2, "max_completion_length": 8, "num_generations": 4, "per_device_train_batch_size": 4}


@pytest.fixture
def light(tmp_path, monkeypatch):
    """Fixture data with a cot.parquet whose every sample reasons, and the evaluate stage's occupancy and cases."""
    params = tmp_params(tmp_path, monkeypatch)
    write_fixture(tmp_path, n_train=3, n_test=2)
    write_eval_fixture(tmp_path)  # occupancy and NAVSIM metric cases: the evaluate stage at the end
    for source in ("nuscenes", "navsim"):
        folder = tmp_path / "data/p3" / source
        cot = [
            dataclasses.replace(s, think_perception="One car ahead.") for s in read_samples(folder / "samples.parquet")
        ]
        write_samples(cot, folder / "cot.parquet")
    cfg = dataclasses.replace(  # the default leaves the stage off (adaptive.train: false)
        params.adaptive, train=True, max_train_samples=2, sft={**params.adaptive.sft, **SFT},
        grpo={**params.adaptive.grpo, **GRPO},
    )  # fmt: skip
    return tmp_path, dataclasses.replace(params, adaptive=cfg)


@pytest.fixture
def workdir(light):
    """``light`` with a real tiny SFT model: the base model (random weights), recorded as a fast SFT."""
    root, params = light
    base_model.main(params)
    shutil.copytree(root / "models/base", root / "models/sft")
    write_trained_mode(root / "models/sft", ["fast"], "sft.mode")
    return root, params


def test_adaptive_stage_trains_records_the_mode_and_resumes(workdir):
    root, params = workdir
    m = adaptive.main(params)
    assert m["prompts"] == 2.0 and m["detailed_targets"] == 1.0  # think_fraction 0.5 of 2 prompts
    assert (m["sft_steps"], m["grpo_steps"], m["max_completion_length"]) == (2.0, 2.0, 8.0)
    assert m["think_fraction_last"] == 0.0 and m["adaptive_bonus_mean"] == 0.0  # 8 tokens: nothing parses
    out = root / "models/adaptive"
    record = read_trained_mode(out)
    assert (record.modes, record.key) == (("adaptive",), "adaptive")
    load_policy(out)
    assert read_trained_mode(root / "models/adaptive-checkpoints/warm").modes == ("adaptive",)
    rows = list(csv.DictReader((root / "reports/adaptive/curve.csv").open()))
    assert [(r["phase"], r["step"]) for r in rows] == [("sft", "1"), ("sft", "2"), ("grpo", "1"), ("grpo", "2")]
    assert {"reward/adaptive", "reward/thinks", "reward/planning", "loss", "kl"} <= set(rows[0])
    written = json.loads((root / "reports/adaptive/metrics.json").read_text())
    assert written["grpo_steps"] == 2.0 and "seconds" not in written  # wall clock goes to timings.json

    client = mlflow.MlflowClient(f"sqlite:///{root}/mlflow.db")
    exp = client.get_experiment_by_name(params.tracking.experiment).experiment_id
    run = client.search_runs([exp], "attributes.run_name = 'adaptive'")[0]
    assert [x.step for x in client.get_metric_history(run.info.run_id, "sft/loss")] == [1, 2]
    assert [x.step for x in client.get_metric_history(run.info.run_id, "reward/thinks")] == [1, 2]
    assert {a.path for a in client.list_artifacts(run.info.run_id)} >= {"model"}

    again = adaptive.main(params)  # same fingerprints: both phases resume at their last checkpoint, nothing trains
    assert again["resumed_from_step"] == 2.0 and again["grpo_steps"] == 2.0 and again["sft_steps"] == 2.0
    assert len(list(csv.DictReader((root / "reports/adaptive/curve.csv").open()))) == 4

    # evaluate scores the folder in adaptive mode only; the fast SFT beside it in fast mode
    from stages import evaluate

    ev = dataclasses.replace(
        params.evaluate,
        models=("sft", "adaptive"),
        benchmarks=("nuscenes",),
        modes=("fast", "detailed", "adaptive"),
        max_samples=2,
        generation=dataclasses.replace(params.evaluate.generation, max_new_tokens=8),
    )
    evaluate.main(dataclasses.replace(params, evaluate=ev))
    report = json.loads((root / "reports/evaluate/all_metrics.json").read_text())
    assert set(report) == {"sft", "adaptive"}  # each once, in its own mode: no sft@adaptive, no adaptive@fast
    assert "think_fraction" not in report["adaptive"]["nuscenes"]  # 8 tokens: nothing parsed, no choice to count
    runtime = (root / "reports/evaluate/runtime.md").read_text()
    assert "| adaptive | adaptive |" in runtime and "| sft | fast |" in runtime and "think fraction" in runtime
    with pytest.raises(ModeMismatchError, match=r"evaluate.modes is \['fast'\], but models/adaptive/ was trained in "):
        evaluate.main(dataclasses.replace(params, evaluate=dataclasses.replace(ev, modes=("fast",))))


def test_a_bad_setting_fails_before_the_checkpoints_are_touched(light):
    root, params = light
    (root / "models/sft").mkdir(parents=True)
    (root / "models/sft/config.json").write_text("{}")
    ckpt = root / "models/adaptive-checkpoints/grpo/checkpoint-1"
    ckpt.mkdir(parents=True)
    for section, key in (("sft", "learning_rate"), ("grpo", "num_generations")):
        bad = {"learning_rate": -1.0} if key == "learning_rate" else {"num_generations": 1}
        cfg = dataclasses.replace(params.adaptive, **{section: {**getattr(params.adaptive, section), **bad}})
        with pytest.raises(SettingsError, match=rf"params.yaml: adaptive.{section}"):
            adaptive.main(dataclasses.replace(params, adaptive=cfg))
        assert ckpt.is_dir()


def test_without_an_sft_model_it_names_the_stage(light):
    root, params = light
    with pytest.raises(FileNotFoundError, match=r"models/sft/: no model to start from .*dvc repro sft"):
        adaptive.main(params)


def test_train_false_writes_only_the_skip_record_and_evaluate_names_it(light):
    from autodrive_p3.evaluation.run import resolve_model

    root, params = light
    off = dataclasses.replace(params, adaptive=dataclasses.replace(params.adaptive, train=False))
    assert adaptive.main(off) == {"skipped": 1.0}  # no SFT model needed: nothing is read
    assert sorted(p.name for p in (root / "models/adaptive").iterdir()) == ["skipped.json"]
    assert (root / "models/adaptive-checkpoints").is_dir()  # every DVC output exists, empty here
    with pytest.raises(FileNotFoundError, match=r"adaptive: no model in .*adaptive.train is false"):
        resolve_model("adaptive", "models")
