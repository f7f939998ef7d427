"""`autodrive-p3 score nuscenes`: files in, hand-computed metrics out, bad input named."""

from __future__ import annotations

import json

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from autodrive_p3.cli import app
from autodrive_p3.data.occupancy import write_occupancy
from autodrive_p3.data.store import StoreError, write_samples
from autodrive_p3.metrics.nuscenes import score_nuscenes
from autodrive_p3.policy.parse import P3Answer, PerceivedObject, PredictedObject, render
from autodrive_p3.types import KeyObject, Sample

from .test_occupancy import box

FUTURE = [(0.0, 2.0 * k) for k in range(1, 7)]
CAR = KeyObject(label="car", bbox_2d=(10.0, 20.0, 60.0, 80.0), action="stop", distance=10.0)


def sample(i: int) -> Sample:
    return Sample(
        sample_id=f"s{i}", source="nuscenes", split="test", scene="scene-0001", frames=(f"f{i}.jpg",),
        image_size=(448, 252), speed=4.0, history=[(0.0, -2.0 * k) for k in range(6, 0, -1)], command="straight",
        future=FUTURE, key_objects=(CAR,), metric_ref=f"tok{i}",
    )  # fmt: skip


@pytest.fixture
def files(tmp_path):
    write_samples([sample(i) for i in range(3)], tmp_path / "samples.parquet")
    behind = [box(step=t, x=0.0, y=-3.0) for t in range(1, 7)]  # a car right behind the ego: hit if standing
    occ = [{"metric_ref": f"tok{i}", "valid": [True] * 6, "boxes": behind} for i in range(3)]
    write_occupancy(occ, tmp_path / "occupancy.parquet")
    good_text = render(
        P3Answer("", (PerceivedObject(CAR.bbox_2d, "car"),), "", (PredictedObject(CAR.bbox_2d, "stop"),), "",
                 tuple((1.0, y) for _, y in FUTURE))
    )  # fmt: skip
    preds = [
        {"sample_id": "s0", "trajectory": [list(p) for p in FUTURE]},  # perfect
        {"sample_id": "s1", "completion": good_text},  # 1 m to the right, perfect boxes and actions
        {"sample_id": "s2", "completion": "I am not sure."},  # unparsable -> hold position (hits the car)
    ]
    (tmp_path / "preds.jsonl").write_text("\n".join(json.dumps(p) for p in preds) + "\n")
    return tmp_path


def test_score_by_hand(files):
    # per-step L2: (0 + 1 + 2k) / 3; the fallback collides at every step (1 of 3 samples)
    out = score_nuscenes(files / "preds.jsonl", files / "samples.parquet")
    assert (out["n_predictions"], out["n_unparsable"], out["n_completions"]) == (3, 1, 2)
    assert out["uniad"]["l2_per_step"] == pytest.approx([(1 + 2 * k) / 3 for k in range(1, 7)])
    assert out["uniad"]["l2_1s"] == pytest.approx(5 / 3)
    assert out["stp3"]["l2_1s"] == pytest.approx((1 + 5 / 3) / 2)
    for conv in ("stp3", "uniad"):
        assert out[conv]["collision_per_step"] == pytest.approx([1 / 3] * 6)
        assert out[conv]["collision_3s"] == pytest.approx(1 / 3)
    assert out["perception_score"] == pytest.approx(0.5) and out["prediction_score"] == pytest.approx(0.5)


def test_cli_writes_json(files):
    result = CliRunner().invoke(
        app,
        ["score", "nuscenes", "--predictions", str(files / "preds.jsonl"), "--samples", str(files / "samples.parquet"),
         "--out", str(files / "out" / "metrics.json")],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert json.loads((files / "out" / "metrics.json").read_text())["n_unparsable"] == 1


def test_parquet_predictions(files):
    pq.write_table(pa.Table.from_pylist([{"sample_id": "s0", "trajectory": [list(p) for p in FUTURE]}]),
                   files / "preds.parquet")  # fmt: skip
    out = score_nuscenes(files / "preds.parquet", files / "samples.parquet", files / "occupancy.parquet")
    assert out["uniad"]["l2_3s"] == 0.0 and "perception_score" not in out


BAD = [
    # unknown sample id
    ('{"sample_id": "nope", "trajectory": []}', KeyError, "nope"),
    # neither trajectory nor completion
    ('{"sample_id": "s0"}', ValueError, "preds.jsonl:1: expected a 'trajectory' or a 'completion'"),
    # broken JSON line
    ('{"sample_id": ', ValueError, "preds.jsonl:1: not valid JSON"),
    # a sample predicted twice
    ('{"sample_id": "s0", "trajectory": null}\n{"sample_id": "s0", "trajectory": null}', ValueError, "twice"),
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


def test_an_absurd_trajectory_is_counted_unparsable_and_scored_as_the_fallback(files):
    rows = [json.loads(line) for line in (files / "preds.jsonl").read_text().splitlines()]
    rows[0]["trajectory"] = [[1e20, 2.0 * k] for k in range(1, 7)]  # finite but no plan
    (files / "preds.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    out = score_nuscenes(files / "preds.jsonl", files / "samples.parquet")
    assert out["n_unparsable"] == 2 and out["uniad"]["n_rejected"] == 0
    json.dumps(out)  # still JSON-ready
