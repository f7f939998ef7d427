"""Stored reference outputs (tests/fixtures/reference, README there): our scorers must reproduce them to 1e-9.

``pdms_self.json`` and ``open_loop.json`` are SELF-REGRESSION fixtures: this project's own outputs, frozen, not yet
cross-checked against navsim / ST-P3 / UniAD (``source.cross_checked`` is false). A ``pdms_navsim-*.json`` written
by ``benchmarks/crosscheck_pdms.py --write-fixtures`` where navsim is installed is picked up the same way.
"""

from __future__ import annotations

import json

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


def test_fixtures_exist_and_are_small():
    assert "pdms_self.json" in PDMS_FILES and (HERE / "open_loop.json").exists()
    assert sum(p.stat().st_size for p in HERE.glob("*.json")) < 500_000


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


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_open_loop_reference(convention):
    data = load("open_loop.json", OPEN_LOOP_SCHEMA)
    occ, valid = rasterize(data["records"], convention)
    assert valid.tolist() == data["mask"]
    got = evaluate(np.array(data["pred"]), np.array(data["gt"]), occ, valid, convention=convention)
    assert mismatches(data["expected"][convention], got) == {}
    assert any(v > 0 for v in data["expected"][convention]["collision_per_step"])  # the inputs do collide


def test_loader_checks_schema_and_source(tmp_path):
    (tmp_path / "a.json").write_text(json.dumps({"schema": "other/1", "source": {}}))
    with pytest.raises(ValueError, match="schema"):
        load("a.json", PDMS_SCHEMA, root=tmp_path)
    (tmp_path / "b.json").write_text(json.dumps({"schema": PDMS_SCHEMA, "source": {"scorer": "x"}}))
    with pytest.raises(ValueError, match="cross-checked"):
        load("b.json", PDMS_SCHEMA, root=tmp_path)


def test_mismatches_is_exact_to_1e9_and_nan_aware():
    assert mismatches({"a": 1.0, "b": None, "c": [1.0, 2.0]}, {"a": 1.0 + 5e-10, "b": float("nan"), "c": [1, 2]}) == {}
    assert set(mismatches({"a": 1.0, "b": None}, {"a": 1.0 + 2e-9, "b": 0.0})) == {"a", "b"}
