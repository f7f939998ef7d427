"""Fault injection: a training stage killed at a random step and rerun ends exactly where an uninterrupted run ends.

The kill is injected where a stage logs a step (``MlflowTracker.log_metrics``): ``Interrupt`` unwinds the stage
like Ctrl-C / SIGTERM (the run is closed KILLED), a *hard* kill skips every clean-up like SIGKILL (the run stays
RUNNING, its process gone). The rerun must resume from the last checkpoint with the trained weights (not the
base ones), finish with bit-identical weights on CPU (same seed, same data order, same RNG states), keep the
whole curve, and mark / link the interrupted MLflow runs. The step is drawn from ``P3_FAULT_SEED`` (random if
unset, printed); ``FAULTS`` counts what was injected and survived (the P3-13 figures).
"""

from __future__ import annotations

import csv
import dataclasses
import os
import random
import shutil
import signal
import subprocess

import mlflow
import pytest
from safetensors.torch import load_file

from autodrive_p3.tracking import MlflowTracker
from stages import base_model
from tests.factories import tmp_params, write_fixture

pytestmark = pytest.mark.slow  # several short trainings each (about a minute)

SEED = int(os.environ.get("P3_FAULT_SEED", random.randrange(10**6)))
FAULTS = {"injected": 0, "survived": 0}


class Interrupt(KeyboardInterrupt):
    """The injected kill."""


def _dead_pid() -> int:
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def _kill_at(m, key: str, step: int, hard: bool) -> None:
    """Patch (in monkeypatch context ``m``) the tracker to die when ``key`` is logged at ``step``."""
    log = MlflowTracker.log_metrics

    def dying(self, metrics, step=None, _at=step):
        if key in metrics and step == _at:
            FAULTS["injected"] += 1
            raise Interrupt(f"injected at {key} step {step}")
        log(self, metrics, step)

    m.setattr(MlflowTracker, "log_metrics", dying)
    if hard:  # SIGKILL: no __exit__ runs; the run stays RUNNING under a pid that no longer exists

        def no_cleanup(self, *exc):
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            self.client.set_tag(self.run_id, "p3.pid", str(_dead_pid()))

        m.setattr(MlflowTracker, "__exit__", no_cleanup)


def _weights(folder):
    return load_file(str(folder / "model.safetensors"))


def _same_weights(a, b) -> bool:
    wa, wb = _weights(a), _weights(b)
    return wa.keys() == wb.keys() and all(bool((wa[k] == wb[k]).all()) for k in wa)


def _curve(path):
    return list(csv.DictReader(path.open()))


def _runs(root, name):
    client = mlflow.MlflowClient(f"sqlite:///{root}/mlflow.db")
    exps = [e.experiment_id for e in client.search_experiments()]
    return client.search_runs(exps, f"attributes.run_name = '{name}'", order_by=["start_time ASC"])


def _sft_params(tmp_path, monkeypatch):
    params = tmp_params(tmp_path, monkeypatch)
    trainer = {**params.sft.trainer, "max_steps": 4, "per_device_train_batch_size": 2, "save_steps": 1}
    trainer |= {"warmup_steps": 0, "save_total_limit": 3}  # no zero-lr first step that would hide a lost update
    warm = dataclasses.replace(params.sft.text_warmup, steps=4, batch_size=4)  # saved every save_steps (1)
    return dataclasses.replace(
        params, sft=dataclasses.replace(params.sft, trainer=trainer, text_warmup=warm, register=False)
    )


def test_sft_killed_in_warmup_and_in_training_resumes_exactly(tmp_path, monkeypatch):
    from stages import sft

    rng = random.Random(SEED)
    warm_kill, sft_kill = rng.randint(1, 4), rng.randint(2, 4)  # SFT: after at least one checkpoint
    print(f"P3_FAULT_SEED={SEED}: kill at warm-up step {warm_kill} (hard), SFT step {sft_kill} (interrupt)")
    ref, run = tmp_path / "ref", tmp_path / "run"
    ref.mkdir()
    params = _sft_params(ref, monkeypatch)
    write_fixture(ref, n_train=3, n_test=1)
    base_model.main(params)
    shutil.copytree(ref, run)
    expected = sft.main(params)

    params = _sft_params(run, monkeypatch)
    with monkeypatch.context() as m:
        _kill_at(m, "warmup/loss", warm_kill, hard=True)
        with pytest.raises(Interrupt):
            sft.main(params)
    with monkeypatch.context() as m:
        _kill_at(m, "loss", sft_kill, hard=False)
        with pytest.raises(Interrupt):
            sft.main(params)
    got = sft.main(params)
    FAULTS["survived"] += 2

    assert _same_weights(ref / "models/sft", run / "models/sft")  # bit-identical on CPU
    assert _curve(run / "reports/sft/curve.csv") == _curve(ref / "reports/sft/curve.csv")  # the whole curve
    for key in ("steps", "train_loss", "loss_first", "loss_last", "warmup_steps", "warmup_loss_last"):
        assert got[key] == expected[key], key
    runs = _runs(run, "sft")
    assert [r.info.status for r in runs] == ["KILLED", "KILLED", "FINISHED"]
    assert all(r.data.tags["p3.finished_run_id"] == runs[-1].info.run_id for r in runs[:2])


def test_grpo_killed_mid_way_resumes_exactly_and_does_not_overrun(tmp_path, monkeypatch, repo_root):
    import stages.grpo
    from autodrive_p3.config import load_params
    from autodrive_p3.data.store import write_samples
    from autodrive_p3.policy.tiny import save_tiny
    from stages.grpo import main
    from tests.factories import make_samples

    fast = {"max_steps": 3, "max_completion_length": 8, "num_generations": 2, "per_device_train_batch_size": 4}
    fast |= {"save_total_limit": 4, "warmup_steps": 0}

    def length(completions, **kwargs):  # the random tiny model never writes a parsable answer: the P3 rewards
        return [float(len(str(c))) for c in completions]  # are all 0, no advantage, no update; this one varies

    length.__name__ = "format"
    monkeypatch.setattr(stages.grpo, "params_rewards", lambda params, cases=None: ([length], [1.0]))
    kill = random.Random(SEED + 1).randint(2, 3)
    print(f"P3_FAULT_SEED={SEED}: GRPO kill at step {kill}")

    def setup(root):
        monkeypatch.chdir(root)
        monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{root}/mlflow.db")
        p = load_params(repo_root / "params.yaml")
        grpo = dataclasses.replace(p.grpo, sources=("nuscenes",), trainer={**p.grpo.trainer, **fast}, eval_samples=0)
        return dataclasses.replace(p, grpo=grpo)

    ref, run = tmp_path / "ref", tmp_path / "run"
    ref.mkdir()
    params = setup(ref)
    samples = make_samples(ref, "nuscenes", 2)
    write_samples(samples, ref / "data/p3/nuscenes/samples.parquet")
    save_tiny(ref / "models/sft", [s.command for s in samples] * 5, params.model.tiny, seed=0)
    shutil.copytree(ref, run)
    main(params)

    params = setup(run)
    with monkeypatch.context() as m:
        _kill_at(m, "reward/total", kill, hard=False)
        with pytest.raises(Interrupt):
            main(params)
    got = main(params)
    FAULTS["survived"] += 1
    assert got["resumed_from_step"] == kill - 1 and got["steps"] == 3
    assert _same_weights(ref / "models/grpo/p3", run / "models/grpo/p3")
    assert not _same_weights(ref / "models/sft", ref / "models/grpo/p3")  # it trained: the comparison means something
    got_curve = _curve(run / "reports/grpo/p3/curve.csv")
    assert [r["step"] for r in got_curve] == ["1", "2", "3"]  # the whole curve, steps before the resume kept
    assert got_curve == _curve(ref / "reports/grpo/p3/curve.csv")  # rewards, KL, entropy: bit-identical
    again = main(params)  # resumed at the final checkpoint: no fourth step, the same model
    assert again["steps"] == 3 and again["train_loss"] == got["train_loss"]
    assert _same_weights(ref / "models/grpo/p3", run / "models/grpo/p3")
    statuses = [r.info.status for r in _runs(run, "grpo-p3")]
    assert statuses == ["KILLED", "FINISHED", "FINISHED"]
    print(f"faults injected {FAULTS['injected']}, survived {FAULTS['survived']}")


def test_sft_process_sigkilled_at_a_random_moment_resumes_exactly(tmp_path, monkeypatch, repo_root):
    """A real SIGKILL of `python -m stages.sft` (it may land while a checkpoint is being written), then a rerun."""
    import sys
    import time

    import yaml

    from autodrive_p3.config import load_params
    from stages import sft

    raw = yaml.safe_load((repo_root / "params.yaml").read_text())
    raw["common"] |= {"data_dir": "data", "models_dir": "models", "reports_dir": "reports"}
    raw["sft"]["trainer"] |= {"max_steps": 6, "per_device_train_batch_size": 2, "save_steps": 1}
    raw["sft"]["trainer"] |= {"warmup_steps": 0, "save_total_limit": 10}
    raw["sft"]["text_warmup"] |= {"steps": 4, "batch_size": 4}
    raw["sft"]["register"] = False
    ref, run = tmp_path / "ref", tmp_path / "run"
    ref.mkdir()
    (ref / "params.yaml").write_text(yaml.safe_dump(raw))
    monkeypatch.chdir(ref)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{ref}/mlflow.db")
    params = load_params("params.yaml")
    write_fixture(ref, n_train=3, n_test=1)
    base_model.main(params)
    shutil.copytree(ref, run)
    sft.main(params)

    rng = random.Random(SEED + 2)
    after = rng.choice(["warmup-1", "warmup-3", "checkpoint-1", "checkpoint-2", "checkpoint-4"])
    delay = rng.uniform(0.0, 0.8)  # anywhere, a checkpoint write included
    print(f"P3_FAULT_SEED={SEED}: SIGKILL {delay:.2f} s after {after} appears")
    env = {**os.environ, "PYTHONPATH": str(repo_root), "MLFLOW_TRACKING_URI": f"sqlite:///{run}/mlflow.db"}
    proc = subprocess.Popen([sys.executable, "-m", "stages.sft"], cwd=run, env=env, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while not (run / "models/sft-checkpoints" / after).exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(delay)
    assert proc.poll() is None, "the stage ended before the kill"
    proc.kill()
    proc.wait()
    FAULTS["injected"] += 1
    rerun = subprocess.run([sys.executable, "-m", "stages.sft"], cwd=run, env=env, capture_output=True, text=True)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    FAULTS["survived"] += 1
    assert _same_weights(ref / "models/sft", run / "models/sft")
    assert _curve(run / "reports/sft/curve.csv") == _curve(ref / "reports/sft/curve.csv")
    statuses = [r.info.status for r in _runs(run, "sft")]
    assert statuses == ["KILLED", "FINISHED"]  # the SIGKILLed run was marked by the rerun
    print(f"faults injected {FAULTS['injected']}, survived {FAULTS['survived']}")


def test_distill_killed_mid_way_resumes_exactly(tmp_path, monkeypatch):
    """distill@fast killed at a random step of the student's training (hard: SIGKILL-like) and rerun: the kept
    answers come from its checkpoint folder (the teacher is not asked again), the student ends bit-identical."""
    from autodrive_p3.policy.trained_mode import write_trained_mode
    from stages import distill
    from tests.stages.test_distill import TRAINER, ScriptedTeacher

    kill = random.Random(SEED + 2).randint(2, 4)
    print(f"P3_FAULT_SEED={SEED}: distill kill at step {kill} (hard)")

    def setup(root):
        params = tmp_params(root, monkeypatch)
        cfg = dataclasses.replace(
            params.distill, modes=("fast",), sources=("nuscenes",), samples_per_prompt=2, threshold=0.5,
            trainer={**params.distill.trainer, **TRAINER, "max_steps": 4, "warmup_steps": 0},
        )  # fmt: skip
        return dataclasses.replace(params, distill=cfg)

    monkeypatch.setattr(distill, "HFBackend", ScriptedTeacher)
    ref, run = tmp_path / "ref", tmp_path / "run"
    ref.mkdir()
    params = setup(ref)
    write_fixture(ref, n_train=3, n_test=1)
    base_model.main(params)
    shutil.copytree(ref / "models/base", ref / "models/grpo/p3")
    write_trained_mode(ref / "models/grpo/p3", ["fast"], "grpo.mode")
    shutil.copytree(ref, run)
    expected = distill.main(params, "fast")

    params = setup(run)
    with monkeypatch.context() as m:
        _kill_at(m, "loss", kill, hard=True)
        with pytest.raises(Interrupt):
            distill.main(params, "fast")
    calls = ScriptedTeacher.calls
    got = distill.main(params, "fast")
    FAULTS["survived"] += 1
    assert got["resumed_from_step"] == kill - 1 and got["steps"] == expected["steps"] == 4
    assert ScriptedTeacher.calls == calls  # the kept answers were read back, not sampled again
    assert _same_weights(ref / "models/distill/fast", run / "models/distill/fast")
    assert not _same_weights(ref / "models/grpo/p3", ref / "models/distill/fast")  # the student trained
    assert _curve(run / "reports/distill/fast/curve.csv") == _curve(ref / "reports/distill/fast/curve.csv")
    assert [r.info.status for r in _runs(run, "distill-fast")] == ["KILLED", "FINISHED"]
