"""The cot stage on tiny samples in tmp_path: template teacher (the default) and the openai teacher."""

from __future__ import annotations

import dataclasses
import json

import pytest

from autodrive_p3.config import load_params
from autodrive_p3.data.store import read_samples, write_samples
from autodrive_p3.tracking import split_timings
from stages import cot
from tests.conftest import REPO_ROOT
from tests.unit.data.cot.fakes import ChatServer, echo_answer, make_sample, openai_cfg, prompt_of


@pytest.fixture
def params(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path}/mlflow.db")
    for source in ("nuscenes", "navsim"):
        samples = [make_sample(i, source, frames_dir=tmp_path, n_objects=i % 3) for i in range(4)]
        samples[3] = dataclasses.replace(samples[3], split="test")  # not a CoT split: left out
        write_samples(samples, tmp_path / "data" / "p3" / source / "samples.parquet")
    return load_params(REPO_ROOT / "params.yaml")


def test_template_teacher(params, tmp_path):
    metrics = cot.main(params)
    for source in ("nuscenes", "navsim"):
        assert metrics[f"{source}_samples"] == 3 and metrics[f"{source}_pass_rate"] == 1.0
        kept = read_samples(tmp_path / f"data/p3/{source}/cot.parquet")
        fast = read_samples(tmp_path / f"data/p3/{source}/cot_fast.parquet")
        assert [s.sample_id for s in kept] == [f"{source}-{i}" for i in range(3)]
        assert all(s.think_perception and s.think_prediction and s.think_planning for s in kept)
        assert [s.sample_id for s in fast] == [s.sample_id for s in kept]
        assert all(not (s.think_perception or s.think_prediction or s.think_planning) for s in fast)
        assert (tmp_path / f"data/p3/{source}/cot_cache").is_dir()
    assert json.loads((tmp_path / "reports/cot/metrics.json").read_text()) == pytest.approx(split_timings(metrics)[0])
    report = json.loads((tmp_path / "reports/cot/report.json").read_text())
    assert report["nuscenes"]["teacher"] == "template" and report["navsim"]["think_planning_chars"]["mean"] > 0


def test_openai_teacher(params, tmp_path):
    # a 503 is retried; the first stage-2 answer of each sample with a "stop" object contradicts the labels and
    # is regenerated; the counts reach the report and the responses the cache
    flipped: set[str] = set()

    def behave(n, body):
        if n == 0:
            return 503, None, 0.0
        prompt = prompt_of(body)
        text = echo_answer(prompt)
        if "<think_prediction>" in prompt and '"action": "stop"' in text and prompt not in flipped:
            flipped.add(prompt)
            text = text.replace('"action": "stop"', '"action": "left"')
        return 200, text, 0.0

    with ChatServer(behave) as server:
        cfg = dataclasses.replace(params.cot, teacher="openai", sources=("nuscenes",), openai=openai_cfg(server.url))
        metrics = cot.main(dataclasses.replace(params, cot=cfg))
    assert (metrics["nuscenes_samples"], metrics["nuscenes_kept"], metrics["nuscenes_pass_rate"]) == (3, 3, 1.0)
    report = json.loads((tmp_path / "reports/cot/report.json").read_text())["nuscenes"]
    assert report["teacher"] == "openai" and report["requests"]["retries"] == 1
    assert report["failed_attempts_by_reason"] == {"prediction:actions": 2}
    assert report["first_try_pass_rate"]["prediction"] == pytest.approx(1 / 3)
    assert len(read_samples(tmp_path / "data/p3/nuscenes/cot.parquet")) == 3
    assert len(list((tmp_path / "data/p3/nuscenes/cot_cache").rglob("*.json"))) == 3 + 5  # 3 perception, 5 stage 2
