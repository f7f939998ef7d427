"""stages/distill.py on tiny fixture data: samples, filters, trains both students, resumes, refuses mismatches."""

from __future__ import annotations

import dataclasses
import json
import shutil

import mlflow
import pytest

from autodrive_p3.answer import parse, target_text
from autodrive_p3.evaluation.run import resolve_model
from autodrive_p3.policy.generate import Generation
from autodrive_p3.policy.model import load_policy
from autodrive_p3.policy.trained_mode import ModeMismatchError, read_trained_mode, write_trained_mode
from autodrive_p3.training.settings import SettingsError
from stages import base_model, distill
from tests.factories import tmp_params, write_fixture

TRAINER = {"max_steps": 2, "save_steps": 1, "per_device_train_batch_size": 2, "num_train_epochs": 1}


@pytest.fixture
def light(tmp_path, monkeypatch):
    """Fixture data and a teacher folder that only records its mode (detailed): for the checks made before any
    model loads."""
    params = tmp_params(tmp_path, monkeypatch)
    write_fixture(tmp_path, n_train=3, n_test=1)
    nuscenes = tmp_path / "data/p3/nuscenes"
    shutil.copy(nuscenes / "samples.parquet", nuscenes / "cot.parquet")  # the fixture's samples carry think texts
    teacher = tmp_path / "models" / "grpo" / "p3"
    teacher.mkdir(parents=True)
    write_trained_mode(teacher, ["detailed"], "grpo.mode")
    cfg = dataclasses.replace(
        params.distill,
        modes=("fast", "detailed"),  # the default trains only the fast student (the embedded chain is fast)
        sources=("nuscenes",),
        samples_per_prompt=2,
        threshold=0.5,
        trainer={**params.distill.trainer, **TRAINER},
    )
    return tmp_path, dataclasses.replace(params, distill=cfg)


@pytest.fixture
def workdir(light):
    """``light`` with a real tiny teacher: the base model (random weights), recorded as trained in detailed mode."""
    root, params = light
    base_model.main(params)
    teacher = root / "models" / "grpo" / "p3"
    shutil.rmtree(teacher)
    shutil.copytree(root / "models" / "base", teacher)
    write_trained_mode(teacher, ["detailed"], "grpo.mode")
    return root, params


class ScriptedTeacher:
    """Stands in for the generation backend only: every even draw is the label answer, every odd one garbage."""

    calls = 0

    def __init__(self, model, processor, cfg, root=".", image_only=False):
        self.cfg = cfg

    def generate(self, samples, mode, progress=None):
        type(self).calls += 1
        texts = [target_text(s, mode) if i % 2 == 0 else "I would keep driving." for i, s in enumerate(samples)]
        return [Generation(s.sample_id, t, 0.0, 1) for s, t in zip(samples, texts, strict=True)]


def test_distill_stage_trains_both_students_and_resumes(workdir, monkeypatch):
    root, params = workdir
    # first the random tiny teacher sampled for real (the generation backend, the rewards): 4 tokens never parse
    cfg = dataclasses.replace(params.distill, max_new_tokens=4, max_train_samples=1)
    with pytest.raises(ValueError, match=r"params.yaml: distill.threshold: no answer of 2 reached 0.5 \(0 parsed"):
        distill.main(dataclasses.replace(params, distill=cfg), "fast")
    assert not (root / "models/distill/fast").exists()
    monkeypatch.setattr(distill, "HFBackend", ScriptedTeacher)
    m = distill.main(params, "fast")
    # 3 prompts x 2 draws: the label answers (reward 1) are kept, the garbage (reward 0) is not
    assert (m["prompts"], m["samples"], m["kept"], m["kept_fraction"]) == (3.0, 6.0, 3.0, 0.5)
    assert m["reward_mean_kept"] == pytest.approx(1.0) and m["reward_mean_all"] == pytest.approx(0.5)
    assert m["steps"] == 2.0 and m["teacher_detailed"] == 1.0 and m["skipped"] == 0.0
    out = root / "models" / "distill" / "fast"
    record = read_trained_mode(out)
    assert (record.modes, record.key) == (("fast",), "distill@fast")
    load_policy(out)
    kept = json.loads((root / "models/distill-checkpoints/fast/kept.json").read_text())["kept"]
    assert len(kept) == 3 and all(parse(k["target"]).is_fast for k in kept)  # think sections emptied
    written = json.loads((root / "reports/distill/fast/metrics.json").read_text())
    assert written["kept_fraction"] == 0.5 and "seconds" not in written  # wall clock goes to timings.json
    assert (root / "reports/distill/fast/curve.csv").read_text().count("\n") == 1 + 2

    client = mlflow.MlflowClient(f"sqlite:///{root}/mlflow.db")
    exp = client.get_experiment_by_name(params.tracking.experiment).experiment_id
    run = client.search_runs([exp], "attributes.run_name = 'distill-fast'")[0]
    assert [x.step for x in client.get_metric_history(run.info.run_id, "loss")] == [1, 2]
    assert {a.path for a in client.list_artifacts(run.info.run_id)} >= {"model", "kept.json"}

    calls = ScriptedTeacher.calls
    again = distill.main(params, "fast")  # same fingerprint: training resumes, the teacher is not asked again
    assert again["resumed_from_step"] == 2.0 and again["kept"] == 3.0 and ScriptedTeacher.calls == calls

    d = distill.main(params, "detailed")
    assert read_trained_mode(root / "models/distill/detailed").modes == ("detailed",)
    kept = json.loads((root / "models/distill-checkpoints/detailed/kept.json").read_text())["kept"]
    assert d["kept"] == 3.0 and any(not parse(k["target"]).is_fast for k in kept)  # the reasoning is kept
    # evaluate resolves the students by name (evaluate.models: distill/fast, distill/detailed)
    assert resolve_model("distill/detailed", "models")[0] == "distill/detailed"


def test_a_detailed_student_from_a_fast_teacher_is_refused_before_anything_runs(light):
    root, params = light
    write_trained_mode(root / "models/grpo/p3", ["fast"], "grpo.mode")
    with pytest.raises(ModeMismatchError, match=r"distill@detailed is 'detailed'.*\(grpo.mode, "):
        distill.main(params, "detailed")
    assert not (root / "models/distill-checkpoints").exists()


def test_a_bad_setting_fails_before_the_checkpoints_are_touched(light):
    root, params = light
    ckpt = root / "models/distill-checkpoints/fast/checkpoint-4"
    ckpt.mkdir(parents=True)
    broken = dataclasses.replace(
        params, distill=dataclasses.replace(params.distill, trainer={**params.distill.trainer, "learning_rate": -1.0})
    )
    with pytest.raises(SettingsError, match=r"params.yaml: distill.trainer.learning_rate"):
        distill.main(broken, "fast")
    assert ckpt.is_dir()


def test_a_mode_left_out_of_distill_modes_is_skipped_and_evaluate_names_it(light):
    root, params = light
    only_fast = dataclasses.replace(params, distill=dataclasses.replace(params.distill, modes=("fast",)))
    assert distill.main(only_fast, "detailed") == {"skipped": 1.0}
    assert not (root / "models/distill/detailed/config.json").exists()
    assert (root / "models/distill-checkpoints/detailed").is_dir()  # every DVC output exists, empty here
    with pytest.raises(FileNotFoundError, match=r"distill/detailed: no model .*distill.modes is \['fast'\]"):
        resolve_model("distill/detailed", "models")
