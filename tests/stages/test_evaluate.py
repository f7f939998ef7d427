"""evaluate stage on fixture data: baselines and an (untrained, unparsable) model, reports per model x benchmark."""

from __future__ import annotations

import dataclasses
import json

import pyarrow.parquet as pq
import pytest

from autodrive_p3.config import load_params
from stages import base_model, evaluate
from tests.conftest import REPO_ROOT
from tests.factories import tmp_params, write_eval_fixture, write_fixture


def test_evaluate_stage(tmp_path, monkeypatch):
    params = tmp_params(tmp_path, monkeypatch)
    generation = dataclasses.replace(params.evaluate.generation, max_new_tokens=4)
    ev = dataclasses.replace(
        params.evaluate,
        models=("base", "constant_velocity", "ego_mlp", "gt"),
        generation=generation,
        ego_mlp=dataclasses.replace(params.evaluate.ego_mlp, epochs=20),
    )
    params = dataclasses.replace(params, evaluate=ev)
    write_fixture(tmp_path, n_train=3, n_test=2)
    write_eval_fixture(tmp_path)
    base_model.main(params)
    flat = evaluate.main(params)
    report = json.loads((tmp_path / "reports/evaluate/metrics.json").read_text())
    assert flat["gt.nuscenes.stp3/l2_3s"] == 0.0 and report["gt"]["nuscenes"]["perception"] == 1.0
    # 4 new tokens cannot make a six-tag answer: every base answer falls back to constant velocity.
    assert report["base"]["navsim"]["unparsable_rate"] == 1.0
    for bench, key in (("nuscenes", "uniad/l2_avg"), ("nuscenes", "stp3/collision_avg"), ("navsim", "pdms_v1")):
        assert report["base"][bench][key] == report["constant_velocity"][bench][key]
    assert report["base"]["nuscenes"]["perception"] == 0.0
    preds = pq.read_table(tmp_path / "reports/evaluate/ego_mlp/navsim/predictions.parquet").to_pylist()
    assert len(preds) == 2 and all(r["parsed"] for r in preds) and "pdms_v1" in preds[0]
    per_model = json.loads((tmp_path / "reports/evaluate/base/nuscenes/metrics.json").read_text())
    full = json.loads((tmp_path / "reports/evaluate/all_metrics.json").read_text())
    assert per_model == full["base"]["nuscenes"] and "stp3/l2_3s" in per_model
    # the DVC metric is the headline: reported metrics only, no timings (they would dirty dvc.lock on a rerun)
    assert set(report["base"]["nuscenes"]) == {
        "stp3/l2_avg",
        "stp3/collision_avg",
        "uniad/l2_avg",
        "uniad/collision_avg",
        "perception",
        "prediction",
        "unparsable_rate",
    }
    timings = json.loads((tmp_path / "reports/evaluate/timings.json").read_text())
    assert "seconds" in timings["gt"] and "hz" in timings["gt"]["navsim"] and "seconds" not in full["gt"]
    assert "hz" not in per_model and "hz" in json.loads(
        (tmp_path / "reports/evaluate/base/nuscenes/timings.json").read_text()
    )
    # the reproduction's per-sample values, read back from these outputs, average to the stage's figures exactly
    from autodrive_p3.evaluation.reproduction import collect_run

    rows = collect_run(tmp_path / "reports", tmp_path / "data", ev.models)
    for model in ev.models:
        for bench, keys in (("nuscenes", ("stp3/l2_avg", "uniad/collision_avg")), ("navsim", ("pdms_v1", "epdms_v2"))):
            mine = [r for r in rows if r["model"] == model and r["benchmark"] == bench]
            assert len(mine) == 2
            for key in keys:
                assert sum(r[key] for r in mine) / 2 == pytest.approx(report[model][bench][key], abs=1e-12), key


def test_zero_max_new_tokens_is_derived_from_the_train_answers(tmp_path, monkeypatch):
    from autodrive_p3.data.sources import read_split
    from autodrive_p3.policy.budget import sample_budget
    from autodrive_p3.policy.model import load_policy

    params = tmp_params(tmp_path, monkeypatch)
    write_fixture(tmp_path, n_train=3, n_test=2)
    base_model.main(params)
    folder = tmp_path / params.common.models_dir / "base"
    gen = dataclasses.replace(params.evaluate.generation, max_new_tokens=0)
    params = dataclasses.replace(params, evaluate=dataclasses.replace(params.evaluate, generation=gen))
    train = [s for b in params.evaluate.benchmarks for s in read_split(params.common.data_dir, b, "train", "fast")]
    expected = sample_budget(load_policy(folder)[1].tokenizer, train, "fast")
    assert evaluate.generation_config(params, folder).max_new_tokens == expected > 16
    fixed = dataclasses.replace(params.evaluate, generation=dataclasses.replace(gen, max_new_tokens=5))
    assert evaluate.generation_config(dataclasses.replace(params, evaluate=fixed), folder).max_new_tokens == 5


def test_grpo_variants_are_scored_on_the_prompts_they_were_trained_on():
    params = load_params(REPO_ROOT / "params.yaml")
    assert evaluate.prompt_inputs("sft", params) == (True, True)
    assert evaluate.prompt_inputs("grpo/p3", params) == (True, True)
    assert evaluate.prompt_inputs("grpo/no_history", params) == (False, True)
    assert evaluate.prompt_inputs("grpo/image_only", params) == (True, False)
