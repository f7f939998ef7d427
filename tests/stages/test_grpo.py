"""stages/grpo.py on tiny data: trains, writes model / metrics / curve, resumes, runs the no-KL variant."""

from __future__ import annotations

import csv
import dataclasses
import json

import pytest

from autodrive_p3.config import load_params
from autodrive_p3.data.store import write_samples
from autodrive_p3.policy.tiny import save_tiny
from autodrive_p3.policy.trained_mode import ModeMismatchError, read_trained_mode, write_trained_mode
from tests.factories import make_samples

# one prompt x 4 completions per step: with 6 prompts an epoch outlasts max_steps (a resume at the end overran)
FAST = {"max_steps": 2, "max_completion_length": 8, "num_generations": 4, "per_device_train_batch_size": 4}


@pytest.fixture
def workdir(tmp_path, monkeypatch, repo_root):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path}/mlflow.db")
    # 6 train prompts: an epoch is longer than max_steps, so a resume at the final checkpoint could overrun
    samples = make_samples(tmp_path, "nuscenes", 6) + make_samples(tmp_path, "nuscenes", 2, split="test")
    write_samples(samples, tmp_path / "data/p3/nuscenes/samples.parquet")
    p = load_params(repo_root / "params.yaml")
    texts = [s.command for s in samples] * 5
    save_tiny(tmp_path / "models/sft", texts, p.model.tiny, seed=0)
    grpo = dataclasses.replace(p.grpo, sources=("nuscenes",), trainer={**p.grpo.trainer, **FAST}, eval_samples=1)
    return tmp_path, dataclasses.replace(p, grpo=grpo)


def test_grpo_stage_trains_writes_and_resumes(workdir):
    from stages.grpo import main

    root, params = workdir
    m = main(params)
    assert m["steps"] == 2 and m["reference_model"] == 1.0
    assert "before/reward" in m and "after/planning" in m  # held-out reward before and after
    assert (root / "models/grpo/p3/model.safetensors").is_file()
    assert not list((root / "models/grpo/p3").glob("*.bin"))  # no pickles in a model folder
    # grpo.mode auto on an SFT folder without a record: sft.mode; recorded for evaluate
    assert read_trained_mode(root / "models/grpo/p3").modes == ("fast",)
    report = root / "reports/grpo/p3"
    assert json.loads((report / "metrics.json").read_text())["steps"] == 2
    rows = list(csv.DictReader((report / "curve.csv").open()))
    assert [r["step"] for r in rows] == ["1", "2"]
    for key in ("reward/format", "reward/perception", "reward/prediction", "reward/planning", "kl", "parse_failures"):
        assert key in rows[0], key
    again = main(params)  # a rerun resumes from the last checkpoint: no new step (TRL's loop ran a third one)
    assert again["resumed_from_step"] == 2.0 and again["steps"] == 2.0
    assert len(list(csv.DictReader((report / "curve.csv").open()))) == 2
    assert again["before/reward"] == m["before/reward"]  # the held-out "before" survives the resume
    lr = params.grpo.trainer["learning_rate"] / 2  # a changed setting (a sweep point) trains afresh
    changed = dataclasses.replace(
        params, grpo=dataclasses.replace(params.grpo, trainer={**params.grpo.trainer, "learning_rate": lr})
    )
    assert main(changed)["resumed_from_step"] == 0.0


def test_no_kl_variant_runs_without_a_reference(workdir):
    from stages.grpo import main

    root, params = workdir
    m = main(params, "no_kl")
    assert m["reference_model"] == 0.0
    rows = list(csv.DictReader((root / "reports/grpo/no_kl/curve.csv").open()))
    assert all(r["kl"] != "" for r in rows)  # measured against a frozen SFT copy, never penalised
    # collapse_step is the first flagged training step when the run collapsed, else -1
    if m["collapsed"] == 1.0:
        assert 1 <= m["collapse_step"] <= m["steps"]
    else:
        assert m["collapsed"] == 0.0 and m["collapse_step"] == -1.0
    written = json.loads((root / "reports/grpo/no_kl/metrics.json").read_text())
    assert (written["collapsed"], written["collapse_step"]) == (m["collapsed"], m["collapse_step"])


@pytest.mark.parametrize(("eval_steps", "passes"), [(1, 3), (2, 2), (3, 2)])  # max_steps 2
def test_an_evaluation_at_the_last_step_is_the_after(workdir, monkeypatch, eval_steps, passes):
    """The held-out evaluations are before (step 0), the trainer's own (every eval_steps and at its last step),
    and after; the trainer's evaluation of the final weights is the after: no second pass of the same weights."""
    from transformers import Trainer

    from stages.grpo import main

    root, params = workdir
    trainer_cfg = {**params.grpo.trainer, "eval_strategy": "steps", "eval_steps": eval_steps}
    params = dataclasses.replace(params, grpo=dataclasses.replace(params.grpo, trainer=trainer_cfg))
    calls = []
    evaluate = Trainer.evaluate

    def counted(self, *args, **kwargs):
        calls.append(self.state.global_step)
        return evaluate(self, *args, **kwargs)

    monkeypatch.setattr(Trainer, "evaluate", counted)
    m = main(params)
    assert len(calls) == passes  # before, then the schedule's: at 1 and 2 / at 2 / at 2 (the trainer's last step)
    rows = list(csv.DictReader((root / "reports/grpo/p3/curve.csv").open()))
    held = [int(r["step"]) for r in rows if r.get("heldout/reward")]
    assert held == sorted({*range(eval_steps, 3, eval_steps), 2})  # every scheduled evaluation is a curve point
    assert m["after/reward"] == float(rows[-1]["heldout/reward"])


@pytest.mark.parametrize(
    ("bad", "key"),
    [({"betaa": 0.1}, "betaa"), ({"learning_rate": -1e-6}, "learning_rate"), ({"max_steps": -6}, "max_steps")],
)
def test_a_bad_setting_fails_before_the_checkpoints_are_touched(workdir, bad, key):
    from autodrive_p3.training.settings import SettingsError
    from stages.grpo import main

    root, params = workdir
    ckpt = root / "models/grpo-checkpoints/p3/checkpoint-1"
    ckpt.mkdir(parents=True)
    broken = dataclasses.replace(params, grpo=dataclasses.replace(params.grpo, trainer={**params.grpo.trainer, **bad}))
    with pytest.raises(SettingsError, match=rf"params.yaml: grpo.trainer.{key}"):
        main(broken)
    assert ckpt.is_dir()


def test_detailed_grpo_from_a_fast_sft_model_is_refused(workdir):
    from stages.grpo import main

    root, params = workdir
    write_trained_mode(root / "models/sft", ["fast"], "sft.mode")
    detailed = dataclasses.replace(params, grpo=dataclasses.replace(params.grpo, mode="detailed"))
    with pytest.raises(ModeMismatchError, match=r"grpo.mode is 'detailed'.*fast mode \(sft.mode"):
        main(detailed)
    assert not (root / "models/grpo-checkpoints/p3").exists()  # refused before anything is trained
