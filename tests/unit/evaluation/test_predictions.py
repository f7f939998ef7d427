"""`autodrive-p3 score nuscenes | navsim` on a predictions file: the stage's rules, hand-computed numbers, bad input
named, and the CLI agreeing with the evaluate stage on the stage's own predictions.parquet."""

from __future__ import annotations

import dataclasses
import json
import math

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from autodrive_p3.answer import P3Answer, PerceivedObject, PredictedObject, render, target_text
from autodrive_p3.cli import app
from autodrive_p3.data.occupancy import write_occupancy
from autodrive_p3.data.store import StoreError, write_samples, write_table
from autodrive_p3.evaluation.predictions import score_nuscenes
from autodrive_p3.evaluation.scoring import navsim_metrics, nuscenes_metrics, score_answers, summary
from autodrive_p3.policy.generate import Generation
from autodrive_p3.types import KeyObject, Sample
from tests.factories import make_sample, straight_case

FUTURE = [(0.0, 2.0 * k) for k in range(1, 7)]
CAR = KeyObject(label="car", bbox_2d=(10.0, 20.0, 60.0, 80.0), action="stop", distance=10.0)


def box(step, x=0.0, y=10.0, yaw=math.pi / 2, length=4.0, width=2.0):
    return dict(step=step, x=x, y=y, yaw=yaw, length=length, width=width, category="vehicle.car", seen=True)


def sample(i: int) -> Sample:
    # 2 m/s: the constant-velocity fallback drives 1 m per 0.5 s step, half the ground truth's 2 m
    return Sample(
        sample_id=f"s{i}", source="nuscenes", split="test", scene="scene-0001", frames=(f"f{i}.jpg",),
        image_size=(448, 252), speed=2.0, history=[(0.0, -1.0 * k) for k in range(6, 0, -1)], command="straight",
        future=FUTURE, key_objects=(CAR,), metric_ref=f"tok{i}",
    )  # fmt: skip


GOOD_TEXT = render(
    P3Answer(
        "",
        (PerceivedObject(CAR.bbox_2d, "car"),),
        "",
        (PredictedObject(CAR.bbox_2d, "stop"),),
        "",
        tuple((1.0, y) for _, y in FUTURE),
    )
)  # fmt: skip  (1 m to the right of the ground truth, perfect boxes and actions)


@pytest.fixture
def files(tmp_path):
    write_samples([sample(i) for i in range(3)], tmp_path / "samples.parquet")
    valid = [[True] * 6, [True] * 4 + [False] * 2, [True] * 6]  # s1's last two future key frames do not exist
    occ = [{"metric_ref": f"tok{i}", "valid": valid[i], "boxes": []} for i in range(3)]
    write_occupancy(occ, tmp_path / "occupancy.parquet")
    preds = [
        {"sample_id": "s0", "planning": [list(p) for p in FUTURE]},  # perfect, no text
        {"sample_id": "s1", "completion": GOOD_TEXT},
        {"sample_id": "s2", "text": "I am not sure."},  # unparsable -> constant velocity
    ]
    (tmp_path / "preds.jsonl").write_text("\n".join(json.dumps(p) for p in preds) + "\n")
    return tmp_path


def test_score_by_hand(files):
    # per-step L2 sum: s0 0, s1 1 (0 at the masked steps 5-6), s2 (CV) k; every sample in the denominator (3)
    out = score_nuscenes(files / "preds.jsonl", files / "samples.parquet")
    per_step = [(0 + (1 if k <= 4 else 0) + k) / 3 for k in range(1, 7)]
    assert out["n"] == 3 and out["unparsable_rate"] == pytest.approx(1 / 3)
    assert out["uniad/l2_1s"] == pytest.approx(per_step[1]) and out["uniad/l2_3s"] == pytest.approx(per_step[5])
    assert out["stp3/l2_1s"] == pytest.approx(sum(per_step[:2]) / 2)
    assert out["stp3/l2_3s"] == pytest.approx(sum(per_step) / 6)
    assert out["stp3/l2_avg"] == pytest.approx((sum(per_step[:2]) / 2 + sum(per_step[:4]) / 4 + sum(per_step) / 6) / 3)
    assert all(out[f"{c}/collision_{t}s"] == 0.0 for c in ("stp3", "uniad") for t in (1, 2, 3))
    # detection scores over the records with text: s1 perfect, s2 unparsable (0)
    assert out["perception"] == pytest.approx(0.5) and out["prediction"] == pytest.approx(0.5)


def test_cli_writes_json(files):
    result = CliRunner().invoke(
        app,
        ["score", "nuscenes", "--predictions", str(files / "preds.jsonl"), "--samples", str(files / "samples.parquet"),
         "--out", str(files / "out" / "metrics.json")],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert json.loads((files / "out" / "metrics.json").read_text())["unparsable_rate"] == pytest.approx(1 / 3)


def test_trajectory_only_records(files):
    # a null or short trajectory is planned by constant velocity and counted; no text: no detection scores
    records = [
        {"sample_id": "s0", "trajectory": [list(p) for p in FUTURE]},
        {"sample_id": "s1", "trajectory": None},
        {"sample_id": "s2", "trajectory": [[0.0, 1.0]]},
    ]
    pq.write_table(pa.Table.from_pylist(records), files / "preds.parquet")
    out = score_nuscenes(files / "preds.parquet", files / "samples.parquet", files / "occupancy.parquet")
    assert out["unparsable_rate"] == pytest.approx(2 / 3) and "perception" not in out
    assert out["uniad/l2_3s"] == pytest.approx(6 / 3)  # s1 masked at step 6, s2's fallback 6 m short


BAD = [
    # unknown sample id
    ('{"sample_id": "nope", "planning": []}', KeyError, "nope"),
    # neither text nor planning
    ('{"sample_id": "s0"}', ValueError, "preds.jsonl:1: expected a 'text'"),
    # broken JSON line
    ('{"sample_id": ', ValueError, "preds.jsonl:1: not valid JSON"),
    # a sample predicted twice
    ('{"sample_id": "s0", "planning": null}\n{"sample_id": "s0", "planning": null}', ValueError, "twice"),
]


@pytest.mark.parametrize(("text", "error", "message"), BAD)
def test_bad_predictions(files, text, error, message):
    (files / "preds.jsonl").write_text(text + "\n")
    with pytest.raises(error, match=message):
        score_nuscenes(files / "preds.jsonl", files / "samples.parquet")


def test_missing_occupancy_is_named(files):
    (files / "occupancy.parquet").unlink()
    with pytest.raises(StoreError, match="occupancy.parquet: occupancy file not found"):
        score_nuscenes(files / "preds.jsonl", files / "samples.parquet")


def scripted(samples, texts):
    return [Generation(s.sample_id, t, 0.5, 10) for s, t in zip(samples, texts, strict=True)]


def test_cli_and_stage_agree_on_nuscenes(tmp_path):
    # The stage's own predictions.parquet, re-scored by the CLI, gives the stage's numbers: an unparsable answer
    # (constant-velocity fallback), invalid future steps (masked), a collision (a car in the right lane).
    samples = [dataclasses.replace(sample(i), frames=make_sample(tmp_path, "nuscenes", i).frames) for i in range(4)]
    write_samples(samples, tmp_path / "samples.parquet")
    right = dataclasses.replace(samples[0], future=[(3.5, y) for _, y in FUTURE])
    texts = [target_text(right, "fast"), "no tags at all", GOOD_TEXT, target_text(samples[3], "detailed")]
    valid = [[True] * 6, [True] * 3 + [False] * 3, [True] * 5 + [False], [True] * 6]
    boxes = [[box(k, x=3.5, y=2.0 * k) for k in range(1, 7)], [], [box(k, x=0.0, y=-6.0) for k in range(1, 7)], []]
    records = [
        {"metric_ref": s.metric_ref, "valid": v, "boxes": b} for s, v, b in zip(samples, valid, boxes, strict=True)
    ]
    write_occupancy(records, tmp_path / "occupancy.parquet")
    rows = score_answers(samples, scripted(samples, texts), perceives=True)
    stage = {**summary(rows), **nuscenes_metrics(rows, samples, tmp_path / "occupancy.parquet")}
    write_table(pa.Table.from_pylist(rows), tmp_path / "predictions.parquet")  # what stages/evaluate.py writes
    result = CliRunner().invoke(
        app,
        ["score", "nuscenes", "--predictions", str(tmp_path / "predictions.parquet"),
         "--samples", str(tmp_path / "samples.parquet"), "--out", str(tmp_path / "cli.json")],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    cli = json.loads((tmp_path / "cli.json").read_text())
    assert stage["stp3/collision_3s"] > 0 and stage["unparsable_rate"] == 0.25  # the cases are exercised
    assert set(cli) == set(stage) - {"latency_mean_s", "latency_p90_s", "hz", "new_tokens_mean"}
    assert cli == pytest.approx({k: stage[k] for k in cli})


def test_cli_and_stage_agree_on_navsim(tmp_path):
    samples = [
        dataclasses.replace(
            make_sample(tmp_path, "navsim", i, "test"), ego_status=(5.0, 0.0, 0.0, 0.0),
            future=[(0.0, 2.5 * k) for k in range(1, 9)], future_heading=(0.0,) * 8, metric_ref=f"case{i}",
        )
        for i in range(2)
    ]  # fmt: skip
    write_samples(samples, tmp_path / "samples.parquet")
    cases = {s.metric_ref: straight_case(s.metric_ref, 5.0) for s in samples}
    (tmp_path / "cases").mkdir()
    (tmp_path / "cases" / "cases.jsonl").write_text("".join(json.dumps(c) + "\n" for c in cases.values()))
    shifted = dataclasses.replace(samples[0], future=[(1.5, 2.0 * k) for k in range(1, 9)])
    texts = [target_text(shifted, "fast"), "<answer_planning>[[0, 1]]</answer_planning>"]
    rows = score_answers(samples, scripted(samples, texts), perceives=True)
    _, per_sample = navsim_metrics(rows, samples, cases)
    write_table(pa.Table.from_pylist(rows), tmp_path / "predictions.parquet")
    result = CliRunner().invoke(
        app,
        ["score", "navsim", "--cases", str(tmp_path / "cases"), "--predictions", str(tmp_path / "predictions.parquet"),
         "--samples", str(tmp_path / "samples.parquet"), "--out", str(tmp_path / "cli.jsonl")],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    cli = [json.loads(line) for line in (tmp_path / "cli.jsonl").read_text().splitlines()]
    assert [(r["sample_id"], r["token"]) for r in cli] == [(s.sample_id, s.metric_ref) for s in samples]
    assert [r["score"] for r in cli] == pytest.approx([p["pdms_v1"] for p in per_sample])
    assert per_sample[0]["pdms_v1"] < 1.0 == per_sample[1]["pdms_v1"]  # the off-route plan loses, CV = reference


def test_score_navsim_needs_one_input(tmp_path):
    result = CliRunner().invoke(app, ["score", "navsim", "--cases", str(tmp_path)])
    assert result.exit_code != 0 and "--trajectories, or --predictions with --samples" in result.output
