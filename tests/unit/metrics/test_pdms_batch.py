"""`autodrive-p3 score navsim`: JSONL in, one JSON line per trajectory out, parallel workers, EC, clear errors."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from autodrive_p3.cli import app
from autodrive_p3.metrics import pdms, pdms_batch
from autodrive_p3.metrics.pdms_batch import score_files, to_json_line
from tests.unit.metrics.pdms_scenes import base_case, random_case, straight


@pytest.fixture
def files(tmp_path):
    cases, trajs = [], []
    for s in range(3):
        case, poses = random_case(s)
        case.update(log_name="log", timestamp=0.5 * s)
        cases.append(case)
        trajs += [
            {"token": case["token"], "poses": poses.tolist(), "id": f"{s}a"},
            {"token": case["token"], "poses": case["pdm_reference"], "id": f"{s}b"},
        ]
    c, t = tmp_path / "cases.jsonl", tmp_path / "traj.jsonl"
    c.write_text("".join(json.dumps(x) + "\n" for x in cases))
    t.write_text("".join(json.dumps(x) + "\n" for x in trajs))
    return c, t, cases, trajs


def test_cli_writes_one_line_per_trajectory(files, tmp_path):
    c, t, cases, trajs = files
    out = tmp_path / "scores.jsonl"
    res = CliRunner().invoke(
        app,
        [
            "score",
            "navsim",
            "--cases",
            str(c),
            "--trajectories",
            str(t),
            "--version",
            "v2",
            "--human-filter",
            "--workers",
            "2",
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["id"] for r in rows] == [x["id"] for x in trajs]  # input order, extra keys copied
    by_token = {x["token"]: x for x in cases}
    for row, traj in zip(rows, trajs, strict=True):
        expected = pdms.score(by_token[traj["token"]], traj["poses"], "v2", human_penalty_filter=True)
        assert {k: row[k] for k in pdms.KEYS["v2"]} == pytest.approx(expected)


def test_extended_comfort_needs_one_trajectory_per_token(files, tmp_path):
    c, t, cases, trajs = files
    with pytest.raises(ValueError, match="one trajectory per token"):
        score_files(c, t, "v2", extended_comfort=True, progress=False)
    t.write_text("".join(json.dumps(x) + "\n" for x in trajs[::2]))
    rows = score_files(c, t, "v2", extended_comfort=True, progress=False)
    assert [r["ec"] == r["ec"] for r in rows] == [False, True, True]  # NaN for the first frame of the log


def test_errors_name_file_line_and_field(files, tmp_path):
    c, t, _, _ = files
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps({"token": "nope", "poses": straight(5)}) + "\n")
    with pytest.raises(ValueError, match=r"bad\.jsonl:1: token 'nope' is not in"):
        score_files(c, bad, progress=False)
    for poses in ([[0, 0, 0]] * 7, "8 x [x, y, heading]"):  # 7 poses; not a list at all
        bad.write_text(json.dumps({"token": "rand0", "poses": poses}) + "\n")
        with pytest.raises(ValueError, match=r"bad\.jsonl:1: poses: expected 8 x \[x, y, heading\] finite numbers"):
            score_files(c, bad, progress=False)
    c.write_text(json.dumps(base_case(token="x", ego={"x": 0})) + "\n")
    with pytest.raises(ValueError, match=r"cases\.jsonl:1: case x: ego: missing"):
        score_files(c, t, progress=False)


def test_defaults_and_the_human_filter_in_process(tmp_path, capsys, monkeypatch):
    # the human drove off-road too: DAC 0 without the v2 human filter, 1 with it; in process (one worker)
    case, poses = base_case(token="h", human_trajectory=straight(10, dy=-6)), straight(10, dy=-6)
    c, t = tmp_path / "cases.jsonl", tmp_path / "traj.jsonl"
    c.write_text(json.dumps(case) + "\n")
    t.write_text(json.dumps({"token": "h", "poses": poses}) + "\n")

    def no_pool(workers):
        raise AssertionError(f"a pool of {workers} for the default of one worker")

    monkeypatch.setattr(pdms_batch, "PdmsPool", no_pool)
    (row,) = score_files(c, t)  # defaults: v1, no human filter, one worker, a progress bar
    assert {k: row[k] for k in pdms.KEYS["v1"]} == pytest.approx(pdms.score(case, poses, "v1"))
    assert "PDMS v1" in capsys.readouterr().err
    (row,) = score_files(c, t, "v2", human_penalty_filter=True, progress=False)
    expected = pdms.score(case, poses, "v2", human_penalty_filter=True)
    assert row["dac"] == 1.0 and {k: row[k] for k in pdms.KEYS["v2"]} == pytest.approx(expected)
    assert capsys.readouterr().err == ""  # progress=False: no bar
    (row,) = score_files(c, t, "v2", progress=False)
    assert row["dac"] == 0.0


def test_to_json_line_writes_nan_as_null():
    # an EC without a previous frame is NaN: null in the output; other values as they are
    line = to_json_line({"token": "t", "ec": float("nan"), "score": 0.5, "n": 1})
    assert line == '{"token": "t", "ec": null, "score": 0.5, "n": 1}'
