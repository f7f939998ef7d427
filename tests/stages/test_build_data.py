"""build_data and dataset_report stages on the hand-built fixtures placed as a world under tmp_path."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from autodrive_p3.config import load_params
from autodrive_p3.data.occupancy import read_occupancy
from autodrive_p3.data.store import read_samples
from autodrive_p3.tracking import split_timings
from stages import build_data, dataset_report
from tests.conftest import REPO_ROOT
from tests.fixtures import navsim_tiny, nuscenes_tiny


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """The fixtures laid out as ``data/world`` under one folder, the build_data stage run once on them."""
    root = tmp_path_factory.mktemp("repo")
    nuscenes_tiny.make_nuscenes(root / "data" / "world" / "nuscenes", version="v1.0-p3synth")
    navsim_tiny.make_navsim(root / "data" / "world" / "navsim")
    p = load_params(REPO_ROOT / "params.yaml")
    cfg = dataclasses.replace(
        p.build_data,
        nuscenes_version="v1.0-p3synth",  # not an official version: the report treats the data as synthetic
        nuscenes_splits={"train": "mini_train"},
        navsim_splits={"test": navsim_tiny.SPLIT},
        workers=1,
    )
    params = dataclasses.replace(p, build_data=cfg)
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(root)
        mp.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{root}/mlflow.db")
        metrics = build_data.main(params)
    return root, params, metrics


@pytest.fixture
def params(world, monkeypatch):
    root, params, _ = world
    monkeypatch.chdir(root)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{root}/mlflow.db")
    return params


def test_build_data_then_dataset_report(world, params):
    tmp_path, _, metrics = world
    assert metrics["nuscenes_samples_train"] == 2 and metrics["navsim_samples_test"] == 3
    nus = read_samples(tmp_path / "data/p3/nuscenes/samples.parquet")
    nav = read_samples(tmp_path / "data/p3/navsim/samples.parquet")
    assert [s.split for s in nus] == ["train"] * 2 and [s.split for s in nav] == ["test"] * 3
    # frames are repo-relative paths that exist
    assert nus[0].frames[0].startswith("data/p3/nuscenes/frames/") and (tmp_path / nus[0].frames[0]).is_file()
    assert nav[0].frames[0].startswith("data/p3/navsim/frames/") and (tmp_path / nav[0].frames[0]).is_file()
    occ = read_occupancy(tmp_path / "data/p3/nuscenes/occupancy.parquet")
    assert [r["metric_ref"] for r in occ] == [s.metric_ref for s in nus]
    assert json.loads((tmp_path / "reports/build_data/metrics.json").read_text()) == pytest.approx(
        split_timings(metrics)[0]
    )

    report = dataset_report.main(params)
    assert report["nuscenes_frames"] == 2 and report["navsim_frames"] == 3
    md = (tmp_path / "reports/dataset_report/dataset_report.md").read_text()
    assert "Key objects per frame" in md and "Key-object positions" in md
    assert "| paper |" not in md  # synthetic data: no paper column
    assert (tmp_path / "reports/dataset_report/nuscenes.png").stat().st_size > 0
    on = dataclasses.replace(params, dataset_report=dataclasses.replace(params.dataset_report, paper_column="on"))
    dataset_report.main(on)
    md = (tmp_path / "reports/dataset_report/dataset_report.md").read_text()
    assert "| paper | 8187 | 9926 | 5121 | 1081 | 76 | 12 | 0.97 |" in md


def test_cli_build_commands(tmp_path):
    from typer.testing import CliRunner

    from autodrive_p3.cli import app

    nuscenes_tiny.make_nuscenes(tmp_path / "nus")
    navsim_tiny.make_navsim(tmp_path / "nav")
    params = str(REPO_ROOT / "params.yaml")
    runner = CliRunner()
    r = runner.invoke(app, ["build", "nuscenes", "--dataroot", str(tmp_path / "nus"), "--version",
                            nuscenes_tiny.VERSION, "--split", "mini_train", "--out", str(tmp_path / "o/n.parquet"),
                            "--params", params])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert len(read_samples(tmp_path / "o/n.parquet")) == 2 and (tmp_path / "o/occupancy.parquet").is_file()
    r = runner.invoke(app, ["build", "navsim", "--root", str(tmp_path / "nav"), "--split", navsim_tiny.SPLIT,
                            "--out", str(tmp_path / "v/s.parquet"), "--params", params])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert [s.split for s in read_samples(tmp_path / "v/s.parquet")] == ["train"] * 3
    (tmp_path / "nus" / nuscenes_tiny.VERSION / "sample.json").write_text("[{")
    r = runner.invoke(app, ["build", "nuscenes", "--dataroot", str(tmp_path / "nus"), "--version",
                            nuscenes_tiny.VERSION, "--split", "mini_train", "--out", str(tmp_path / "x.parquet"),
                            "--params", params])  # fmt: skip
    assert r.exit_code == 1 and "sample.json: not valid JSON" in r.output


@pytest.mark.parametrize(("source", "sample_id"), [("nuscenes", "s06"), ("navsim", navsim_tiny.token(3))])
def test_show_renders_a_png_with_the_projected_trajectory(world, params, source, sample_id):
    from autodrive_p3.data.show import find_sample, navsim_trajectory_pixels, nuscenes_trajectory_pixels, show

    tmp_path = world[0]
    sample = find_sample(sample_id, [tmp_path / "data/p3" / source / "samples.parquet"])
    world = tmp_path / "data/world"
    if source == "nuscenes":
        px = nuscenes_trajectory_pixels(sample, world / "nuscenes", "v1.0-p3synth")
        assert px[:, 0] == pytest.approx(224.0)  # straight ahead: on the image's vertical centre line
    else:
        px = navsim_trajectory_pixels(sample, world / "navsim")
        assert px[:, 0] == pytest.approx((108 + 96) * 672 / 408)  # centre of CAM_F0 in the stitched frame
    assert np.all(np.diff(px[:, 1]) < 0)  # farther waypoints are higher in the image
    out = show(sample_id, tmp_path / "data", world, "v1.0-p3synth", tmp_path / "show.png")
    assert out.stat().st_size > 10_000


def test_cli_show(world, params):
    from typer.testing import CliRunner

    from autodrive_p3.cli import app

    tmp_path = world[0]
    r = CliRunner().invoke(app, ["show", "s07", "--params", str(REPO_ROOT / "params.yaml"), "--out", "s07.png"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "s07.png").stat().st_size > 10_000
    r = CliRunner().invoke(app, ["show", "nope", "--params", str(REPO_ROOT / "params.yaml")])
    assert r.exit_code != 0 and "sample 'nope' not found" in str(r.exception)


@pytest.mark.parametrize("source", ["nuscenes", "navsim"])
def test_show_overlays_a_models_answer(world, params, source, capsys):
    """`show SAMPLE_ID --predictions F`: the model's boxes, labels, actions and plan drawn beside the GT (camera and
    BEV); the plan is projected like the GT future; a record of another sample is named as missing."""
    from PIL import Image

    from autodrive_p3.answer import target_text
    from autodrive_p3.cli import main
    from autodrive_p3.data.show import find_sample, navsim_trajectory_pixels, nuscenes_trajectory_pixels, overlay

    tmp_path = world[0]
    sample_id = "s06" if source == "nuscenes" else navsim_tiny.token(3)
    sample = find_sample(sample_id, [tmp_path / "data/p3" / source / "samples.parquet"])
    moved = dataclasses.replace(sample, future=[(x + 1.5, y) for x, y in sample.future])  # 1.5 m to the right
    record = {"sample_id": sample_id, "text": target_text(moved, "fast")}
    answer = overlay(record, sample)
    assert answer.note == "parsed" and answer.plan[:, 0] == pytest.approx(np.asarray(sample.future)[:, 0] + 1.5)
    assert [label for _, label in answer.boxes] == [f"{o.label} -> {o.action}" for o in sample.key_objects]
    world_dir = tmp_path / "data/world" / source
    if source == "nuscenes":
        gt, plan = (nuscenes_trajectory_pixels(sample, world_dir, "v1.0-p3synth", p) for p in (None, answer.plan))
    else:
        gt, plan = (navsim_trajectory_pixels(sample, world_dir, p) for p in (None, answer.plan))
    assert np.all(plan[:, 0] > gt[:, 0])  # to the right of the GT on the image too
    broken = overlay({"sample_id": sample_id, "text": "drive on", "planning": sample.future, "fallback": True}, sample)
    assert (
        broken.boxes == () and broken.note.startswith("unparsable (missing_tag") and "constant velocity" in broken.note
    )

    preds = tmp_path / f"preds-{source}.jsonl"
    preds.write_text(json.dumps(record) + "\n")
    args = ["show", sample_id, "--params", str(REPO_ROOT / "params.yaml")]
    assert main([*args, "--out", "gt.png"]) == 0
    assert main([*args, "--out", "both.png", "--predictions", str(preds)]) == 0
    gt_png, both_png = (
        np.asarray(Image.open(tmp_path / f).convert("RGB")).astype(int) for f in ("gt.png", "both.png")
    )
    assert gt_png.shape == both_png.shape and np.abs(gt_png - both_png).sum() > 0
    preds.write_text(json.dumps({**record, "sample_id": "other"}) + "\n")
    capsys.readouterr()
    assert main([*args, "--predictions", str(preds)]) == 1
    assert f"no prediction for sample '{sample_id}'" in capsys.readouterr().err
