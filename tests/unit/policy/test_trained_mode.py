"""policy.trained_mode: a folder's recorded thinking mode and the checks that keep a chain in one mode."""

from __future__ import annotations

import json

import pytest

from autodrive_p3.policy.trained_mode import (
    FILE,
    ModeMismatchError,
    read_trained_mode,
    resolve_mode,
    scored_modes,
    write_trained_mode,
)


def test_round_trip_and_no_record(tmp_path):
    assert read_trained_mode(tmp_path) is None
    write_trained_mode(tmp_path, ["detailed"], "sft.mode")
    rec = read_trained_mode(tmp_path)
    assert rec.modes == ("detailed",) and rec.key == "sft.mode" and rec.file == tmp_path / FILE
    with pytest.raises(ValueError, match="modes must be"):
        write_trained_mode(tmp_path, ["slow"], "sft.mode")


@pytest.mark.parametrize(
    ("body", "field"),
    [("{", "not valid JSON"), ('{"schema": "x"}', "schema"), ('{"schema": "p3-mode/1", "modes": []}', "modes"),
     ('{"schema": "p3-mode/1", "modes": ["fast"]}', "key")],
)  # fmt: skip
def test_a_bad_record_names_the_file_and_the_field(tmp_path, body, field):
    (tmp_path / FILE).write_text(body)
    with pytest.raises(ValueError, match=f"{FILE}: {field}"):
        read_trained_mode(tmp_path)


def test_resolve_follows_or_refuses(tmp_path):
    assert resolve_mode(tmp_path, "auto", "grpo.mode", default="fast") == "fast"  # no record: the default
    assert resolve_mode(tmp_path, "detailed", "grpo.mode") == "detailed"  # no record: anything goes
    write_trained_mode(tmp_path, ["fast"], "sft.mode")
    assert resolve_mode(tmp_path, "auto", "grpo.mode", default="detailed") == "fast"  # the record wins
    assert resolve_mode(tmp_path, "fast", "grpo.mode") == "fast"
    with pytest.raises(ModeMismatchError, match=r"grpo.mode is 'detailed'.*fast mode \(sft.mode, "):
        resolve_mode(tmp_path, "detailed", "grpo.mode")


def test_scored_modes(tmp_path):
    base, sft = tmp_path / "base", tmp_path / "sft"
    sft.mkdir()
    write_trained_mode(sft, ["detailed"], "sft.mode")
    assert scored_modes(sft, ["fast", "detailed"], "evaluate.modes", ["detailed"]) == ["detailed"]
    assert scored_modes(base, ["fast", "detailed"], "evaluate.modes", ["detailed"]) == ["detailed"]
    with pytest.raises(ModeMismatchError, match=r"evaluate.modes is \['fast'\].*detailed mode \(sft.mode"):
        scored_modes(sft, ["fast"], "evaluate.modes", [])
    assert json.loads((sft / FILE).read_text())["modes"] == ["detailed"]


def test_an_adaptive_folder_is_scored_in_adaptive_mode_only_and_the_base_never_is(tmp_path):
    import dataclasses

    from autodrive_p3.config import load_params
    from autodrive_p3.policy.trained_mode import model_modes
    from tests.conftest import REPO_ROOT

    adaptive, sft, base = tmp_path / "adaptive", tmp_path / "sft", tmp_path / "base"
    for folder, mode, key in ((adaptive, "adaptive", "adaptive"), (sft, "fast", "sft.mode")):
        folder.mkdir()
        write_trained_mode(folder, [mode], key)
    p = load_params(REPO_ROOT / "params.yaml")
    every = dataclasses.replace(p, evaluate=dataclasses.replace(p.evaluate, modes=("fast", "detailed", "adaptive")))
    assert every == p  # the default scores all three
    folders = {"base": base, "sft": sft, "adaptive": adaptive, "gt": None}
    # the untrained base follows the fast / detailed chain beside it, never adaptive (it has no choice to measure)
    assert model_modes(every, folders) == {"base": ["fast"], "sft": ["fast"], "adaptive": ["adaptive"], "gt": ["fast"]}
    only_adaptive = {"base": base, "adaptive": adaptive}
    assert model_modes(every, only_adaptive) == {"base": ["fast"], "adaptive": ["adaptive"]}  # sft.mode: fast
    # an adaptive folder without adaptive in evaluate.modes is refused, naming the keys
    without = dataclasses.replace(p, evaluate=dataclasses.replace(p.evaluate, modes=("fast", "detailed")))
    with pytest.raises(ModeMismatchError, match=r"evaluate.modes is \['fast', 'detailed'\], but .*adaptive mode "):
        model_modes(without, folders)
    # a fast or detailed prompt to an adaptive model (autodrive-p3 evaluate --mode) is refused likewise
    with pytest.raises(ModeMismatchError, match=r"--mode is 'fast', but .* was trained in adaptive mode \(adaptive, "):
        resolve_mode(adaptive, "fast", "--mode")
    assert resolve_mode(adaptive, "auto", "--mode") == "adaptive"
