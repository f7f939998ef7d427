"""evaluate stage on fixture data: baselines and an (untrained, unparsable) model, reports per model x benchmark."""

from __future__ import annotations

import dataclasses
import json
import math

import pyarrow.parquet as pq
import pytest

from autodrive_p3.config import load_params
from autodrive_p3.policy.trained_mode import ModeMismatchError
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
    preds = pq.read_table(tmp_path / "reports/evaluate/predictions/ego_mlp/navsim.parquet").to_pylist()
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
    from autodrive_p3.evaluation.run import generation_config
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
    assert generation_config(gen, folder, lambda: train, "fast").max_new_tokens == expected > 16
    fixed = dataclasses.replace(gen, max_new_tokens=5)
    assert generation_config(fixed, folder, lambda: [], "fast").max_new_tokens == 5


def test_grpo_variants_are_scored_on_the_prompts_they_were_trained_on():
    params = load_params(REPO_ROOT / "params.yaml")
    assert evaluate.prompt_inputs("sft", params) == (True, True)
    assert evaluate.prompt_inputs("grpo/p3", params) == (True, True)
    assert evaluate.prompt_inputs("grpo/no_history", params) == (False, True)
    assert evaluate.prompt_inputs("grpo/image_only", params) == (True, False)


def test_evaluate_command_gives_the_stage_numbers(tmp_path, monkeypatch, capsys):
    """`autodrive-p3 evaluate MODEL` on the stage's inputs: the same metrics and per-sample rows as the stage
    (latency aside), for a model folder (by name and by path) and the baselines, on both benchmarks."""
    import yaml

    from autodrive_p3.cli import main as cli
    from autodrive_p3.evaluation.run import predictions_path

    tmp_params(tmp_path, monkeypatch)  # cwd and MLflow store in tmp_path
    raw = yaml.safe_load((REPO_ROOT / "params.yaml").read_text())
    raw["common"].update(data_dir="data", models_dir="models", reports_dir="reports")
    raw["evaluate"].update(models=["base", "ego_mlp", "gt"])
    raw["evaluate"]["generation"]["max_new_tokens"] = 4
    raw["evaluate"]["ego_mlp"]["epochs"] = 20
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(raw))
    params = load_params(tmp_path / "params.yaml")
    write_fixture(tmp_path, n_train=3, n_test=2)
    write_eval_fixture(tmp_path)
    base_model.main(params)
    evaluate.main(params)
    timing = {"latency_mean_s", "latency_p90_s", "hz", "max_new_tokens"}
    for model in ("base", str(tmp_path / "models" / "base"), "ego_mlp", "gt"):
        name = "base" if model.endswith("base") else model
        for bench in ("nuscenes", "navsim"):
            out = tmp_path / "cli" / name / bench
            argv = ["evaluate", model, "--benchmark", bench, "--samples", f"data/p3/{bench}/samples.parquet"]
            capsys.readouterr()  # what the stage printed
            assert cli([*argv, "--out", str(out)]) == 0
            printed = json.loads(capsys.readouterr().out)
            stage = json.loads((tmp_path / "reports/evaluate" / name / bench / "metrics.json").read_text())
            mine = json.loads((out / "metrics.json").read_text())
            assert {k: v for k, v in printed.items() if k not in timing} == {
                k: v for k, v in mine.items() if k not in timing
            }
            assert {k: v for k, v in mine.items() if k not in timing} == {
                k: v for k, v in stage.items() if k not in timing
            }, (model, bench)
            stage_rows = pq.read_table(predictions_path(tmp_path / "reports/evaluate", name, bench)).to_pylist()
            cli_rows = pq.read_table(out / "predictions.parquet").to_pylist()
            for rows in (stage_rows, cli_rows):
                for r in rows:
                    del r["latency_s"]
                    r.update({k: "nan" for k, v in r.items() if isinstance(v, float) and math.isnan(v)})
            assert cli_rows == stage_rows, (model, bench)
    assert (
        mine.get("max_new_tokens") is None
        and json.loads((tmp_path / "cli/base/navsim/metrics.json").read_text())["max_new_tokens"] == 4
    )


@pytest.mark.parametrize(
    ("model", "message"),
    [
        ("models:/p3-policy@champion", "error: registered model 'p3-policy' not found (known: none)"),
        ("no-such-model", "no-such-model: not a model folder"),
    ],
)
def test_evaluate_command_names_a_model_it_cannot_resolve(tmp_path, monkeypatch, capsys, model, message):
    tmp_params(tmp_path, monkeypatch)
    write_fixture(tmp_path, n_train=1, n_test=1)
    from autodrive_p3.cli import main as cli

    argv = ["evaluate", model, "--benchmark", "nuscenes", "--samples", "data/p3/nuscenes/samples.parquet"]
    assert cli([*argv, "--out", "o"]) == 1
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error")]
    assert len(err) == 1 and err[0].startswith(message if message.startswith("error") else f"error: {message}")


def test_models_are_scored_in_the_modes_they_were_trained_for(tmp_path, monkeypatch):
    from autodrive_p3.policy.trained_mode import write_trained_mode

    params = tmp_params(tmp_path, monkeypatch)
    ev = dataclasses.replace(
        params.evaluate,
        models=("base", "constant_velocity"),
        benchmarks=("nuscenes",),
        generation=dataclasses.replace(params.evaluate.generation, max_new_tokens=4),
    )
    params = dataclasses.replace(params, evaluate=ev)
    write_fixture(tmp_path, n_train=3, n_test=2)
    write_eval_fixture(tmp_path)
    base_model.main(params)
    write_trained_mode(tmp_path / "models/base", ["fast", "detailed"], "test")  # as if trained in both
    folders = {"base": tmp_path / "models/base", "constant_velocity": None}
    assert evaluate.model_modes(params, folders) == {"base": ["fast", "detailed"], "constant_velocity": ["fast"]}
    evaluate.main(params)
    report = json.loads((tmp_path / "reports/evaluate/all_metrics.json").read_text())
    clock = json.loads((tmp_path / "reports/evaluate/timings.json").read_text())  # wall clock, beside it
    assert set(report) == {"base", "base@detailed", "constant_velocity"}
    assert set(json.loads((tmp_path / "reports/evaluate/metrics.json").read_text())) == set(report)  # the headline
    for entry in ("base", "base@detailed"):
        assert {"new_tokens_mean", "stp3/l2_avg"} <= set(report[entry]["nuscenes"])
        assert {"latency_mean_s", "latency_p90_s", "hz"} <= set(clock[entry]["nuscenes"])
    assert (tmp_path / "reports/evaluate/predictions/base@detailed/nuscenes.parquet").is_file()
    table = (tmp_path / "reports/evaluate/runtime.md").read_text()
    rows = [line for line in table.splitlines() if line.startswith("| base |")]
    assert [r.split(" | ")[1] for r in rows] == ["fast", "detailed"]
    hz = clock["base@detailed"]["nuscenes"]["hz"]
    assert f"| {hz:.2f} |" in rows[1]  # generated from the stage's own metrics
    # a fast prompt to a model trained only in detailed mode is refused, naming the keys, before anything runs
    write_trained_mode(tmp_path / "models/base", ["detailed"], "sft.mode")
    fast_only = dataclasses.replace(params, evaluate=dataclasses.replace(ev, modes=("fast",)))
    with pytest.raises(ModeMismatchError, match=r"evaluate.modes is \['fast'\].*detailed mode \(sft.mode"):
        evaluate.main(fast_only)
