"""`autodrive-p3 score navsim`: JSONL in, one JSON line per trajectory out, parallel workers, EC, clear errors."""

from __future__ import annotations

import json
import re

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
        assert set(row) == {"id", "token", *pdms.KEYS["v2"]}  # the copied keys and the scores, not the poses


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
    # 7 poses; not a list at all; a null (a NaN as to_json_line writes it), which needs the float64 conversion
    for poses in ([[0, 0, 0]] * 7, "8 x [x, y, heading]", [[0, 0, None]] + [[0, 0, 0]] * 7):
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
    err = capsys.readouterr().err
    assert "PDMS v1: 100%" in err and "1/1" in err  # the bar: version, total
    assert re.search(r"[0-9.]+(traj/s|s/traj)\]", err)  # and its unit, trajectories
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


def test_read_trajectories_lines(tmp_path):
    # blank lines are skipped (the reading goes on); a line that is not an object, or not JSON, names its line
    t = tmp_path / "t.jsonl"
    good = json.dumps({"token": "a", "poses": straight(5)})
    t.write_text(good + "\n\n" + good.replace('"a"', '"b"') + "\n")
    assert [r["token"] for r in pdms_batch.read_trajectories(t)] == ["a", "b"]
    t.write_text(good + "\n[1, 2]\n")
    with pytest.raises(ValueError, match=r"t\.jsonl:2: token: expected a string$"):
        pdms_batch.read_trajectories(t)
    t.write_text("{oops\n")
    with pytest.raises(ValueError, match=r"t\.jsonl:1: not JSON \("):
        pdms_batch.read_trajectories(t)


def test_score_trajectories_defaults_pool_and_folder(files, tmp_path, monkeypatch, capsys):
    c, _, cases, trajs = files
    folder = tmp_path / "cases"
    folder.mkdir()
    (folder / "part.jsonl").write_text(c.read_text())  # a folder of metric-case files reads the same
    pools = []

    class FakePool:  # in process, but records that the pool was used and closed
        def __init__(self, workers):
            pools.append({"workers": workers, "closed": False})

        def map(self, fn, tasks):
            pools[-1]["tasks"] = len(tasks)
            return [fn({}, t) for t in tasks]

        def close(self):
            pools[-1]["closed"] = True

    monkeypatch.setattr(pdms_batch, "PdmsPool", FakePool)
    rows = pdms_batch.score_trajectories(folder, trajs[:2], progress=False)  # defaults: v1, one worker
    by_token = {x["token"]: x for x in cases}
    for row, traj in zip(rows, trajs[:2], strict=True):
        expected = pdms.score(by_token[traj["token"]], traj["poses"], "v1")
        assert {k: row[k] for k in pdms.KEYS["v1"]} == pytest.approx(expected) and "ec" not in row
    assert pools == []
    assert pdms_batch.score_trajectories(c, trajs[:2], workers=2, progress=False) == rows
    assert pools == [{"workers": 2, "closed": True, "tasks": 1}]  # the pool scored the one token's group
    pdms_batch.score_trajectories(c, trajs[:1])
    assert "PDMS v1: 100%" in capsys.readouterr().err  # a progress bar by default
    with pytest.raises(ValueError, match=r"^trajectories:1: token 'nope' is not in "):
        pdms_batch.score_trajectories(c, [{"token": "nope", "poses": trajs[0]["poses"]}])
    with pytest.raises(ValueError, match=r"^extended comfort exists in navsim v2 only \(use version v2\)$"):
        pdms_batch.score_trajectories(c, trajs, extended_comfort=True)
    with pytest.raises(ValueError, match="^extended comfort needs exactly one trajectory per token$"):
        pdms_batch.score_trajectories(c, trajs, "v2", extended_comfort=True)
