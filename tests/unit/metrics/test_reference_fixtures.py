"""Stored reference outputs (tests/fixtures/reference, README there): our scorers must reproduce them to 1e-9.

CROSS-CHECKED fixtures, written by the reference code itself (``make reference-fixtures`` where it is installed):
``pdms_navsim-main.json`` (navsim main: v2 EPDMS with and without the human filter, and the one-stage dataset
aggregation with extended comfort over consecutive frames), ``pdms_navsim-v1.1.json`` (v1 PDMS),
``open_loop_stp3.json`` and ``open_loop_uniad.json`` (the original ST-P3 / UniAD ``PlanningMetric``).
``open_loop.json`` is a SELF-REGRESSION fixture (our own outputs in both conventions, ``cross_checked: false``).
Every ``pdms*.json`` / ``open_loop*.json`` here is picked up.
"""

from __future__ import annotations

import numpy as np
import pytest

from autodrive_p3.metrics import pdms
from autodrive_p3.metrics.occupancy import rasterize
from autodrive_p3.metrics.open_loop import CONVENTIONS, evaluate
from tests.fixtures.reference import HERE, OPEN_LOOP_SCHEMA, PDMS_SCHEMA, load, mismatches

PDMS_FILES = sorted(p.name for p in HERE.glob("pdms*.json"))
MODES = {"v1": ("v1", False), "v2": ("v2", False), "v2_hpf": ("v2", True)}


def _pdms_groups() -> list[tuple[str, str, str]]:
    """(file, token, mode) for every case and mode stored (one parametrised test each)."""
    out = []
    for name in PDMS_FILES:
        data = load(name, PDMS_SCHEMA)
        seen = {}
        for row in data["scores"]:
            for mode in row["expected"]:
                seen[(row["token"], mode)] = None
        out += [(name, token, mode) for token, mode in seen]
    return out


_LOADED: dict[str, dict] = {}


def _data(name: str) -> dict:
    if name not in _LOADED:
        _LOADED[name] = load(name, PDMS_SCHEMA)
    return _LOADED[name]


CROSS_CHECKED = ("pdms_navsim-main.json", "pdms_navsim-v1.1.json", "open_loop_stp3.json", "open_loop_uniad.json")


def test_fixtures_exist_and_are_small():
    for name in CROSS_CHECKED:
        data = load(name, PDMS_SCHEMA if name.startswith("pdms") else OPEN_LOOP_SCHEMA)
        assert data["source"]["cross_checked"] is True, name
    assert (HERE / "open_loop.json").exists()
    assert sum(p.stat().st_size for p in HERE.glob("*.json")) < 500_000


def test_navsim_fixtures_cover_every_mode_and_the_dataset_runs():
    modes = {m for name in PDMS_FILES for r in _data(name)["scores"] for m in r["expected"]}
    assert modes == set(MODES)
    runs = _data("pdms_navsim-main.json")["datasets"]
    assert {(r["run"], r["human_penalty_filter"]) for r in runs} == {
        (run, hpf) for run in ("steady", "brakes then swerves") for hpf in (False, True)
    }
    # EC is defined on the frames with a previous one and takes both values somewhere (the runs test its weight)
    ec = [e["ec"] for r in runs for e in r["expected"]]
    assert None in ec and 0.0 in ec and 1.0 in ec


@pytest.mark.parametrize(("name", "token", "mode"), _pdms_groups())
def test_pdms_reference(name, token, mode):
    data = _data(name)
    case = next(c for c in data["cases"] if c["token"] == token)
    rows = [r for r in data["scores"] if r["token"] == token and mode in r["expected"]]
    version, hpf = MODES[mode]
    got = pdms.score_many(case, np.array([r["poses"] for r in rows]), version, human_penalty_filter=hpf)
    bad = {r["trajectory"]: mismatches(r["expected"][mode], g) for r, g in zip(rows, got, strict=True)}
    assert {k: v for k, v in bad.items() if v} == {}


@pytest.mark.parametrize("name", PDMS_FILES)
def test_pdms_dataset_reference(name):
    data = _data(name)
    by_token = {c["token"]: c for c in data["cases"]}
    for run in data["datasets"]:
        cases = [by_token[t] for t in run["poses"]]
        got = pdms.score_dataset(cases, run["poses"], "v2", human_penalty_filter=run["human_penalty_filter"])
        assert [r["token"] for r in got] == [r["token"] for r in run["expected"]]
        for e, g in zip(run["expected"], got, strict=True):
            assert mismatches({k: v for k, v in e.items() if k != "token"}, g) == {}, (run["run"], e["token"])


OPEN_LOOP_FILES = sorted(p.name for p in HERE.glob("open_loop*.json"))


def _open_loop_groups() -> list[tuple[str, str]]:
    """(file, convention) for every convention a file stores expected values for."""
    return [(n, c) for n in OPEN_LOOP_FILES for c in load(n, OPEN_LOOP_SCHEMA)["expected"]]


@pytest.mark.parametrize(("name", "convention"), _open_loop_groups())
def test_open_loop_reference(name, convention):
    assert convention in CONVENTIONS
    data = load(name, OPEN_LOOP_SCHEMA)
    occ, valid = rasterize(data["records"], convention)
    assert valid.tolist() == data["mask"]
    got = evaluate(np.array(data["pred"]), np.array(data["gt"]), occ, valid, convention=convention)
    assert mismatches(data["expected"][convention], got) == {}
