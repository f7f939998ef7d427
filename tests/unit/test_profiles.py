"""Params profiles: validated against the schema, printed as `dvc exp run -S` overrides."""

from __future__ import annotations

import pytest
import yaml

from autodrive_p3.config import ConfigError, read_yaml
from autodrive_p3.profiles import load_profile, merge, overrides


def test_shipped_profiles_validate(repo_root):
    for path in (repo_root / "infra/profiles").glob("*.yaml"):
        assert overrides(load_profile(path, repo_root / "params.yaml"))


def test_unknown_key_in_profile_is_named(tmp_path, repo_root):
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump({"common": {"seeed": 1}}))
    with pytest.raises(ConfigError, match=r"p.yaml: common.seeed: unknown key"):
        load_profile(p, repo_root / "params.yaml")


def test_bad_value_in_profile_fails_before_any_run(tmp_path, repo_root):
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump({"common": {"seed": -5}}))
    with pytest.raises(ConfigError, match="seed must be >= 0"):
        load_profile(p, repo_root / "params.yaml")


def test_overrides_are_shell_safe():
    assert overrides({"a": {"b": [1, 2], "c": True}}) == ["a.b=[1,2]", "a.c=true"]
    with pytest.raises(ConfigError, match="whitespace"):
        overrides({"a": {"name": "two words"}})


def test_merge_is_deep_and_copies():
    base = {"a": {"b": 1, "c": 2}}
    assert merge(base, {"a": {"b": 5}}) == {"a": {"b": 5, "c": 2}}
    assert base == {"a": {"b": 1, "c": 2}}


def _untrained_evaluated(p: dict) -> list[str]:
    """The models of ``evaluate.models`` that these params do not train (evaluate would refuse each by name)."""
    bad = []
    for name in p["evaluate"]["models"]:
        if name.startswith("distill/"):
            mode = name.split("/", 1)[1]
            if mode not in p["distill"]["modes"] or (mode == "detailed" and p["sft"]["mode"] != "detailed"):
                bad.append(name)
        elif name == "adaptive" and not p["adaptive"]["train"]:
            bad.append(name)
    return bad


@pytest.mark.parametrize("profile", [None, "modes.yaml", "paper.yaml"])
def test_a_chain_evaluates_only_the_models_it_trains(repo_root, profile):
    # The default graph and the two profiles that run the whole chain (demo and smoke set evaluate.models per
    # point in flows.reproduce). A profile that changes one of the keys without the others fails here, not
    # after an hour of training in the evaluate stage.
    base = read_yaml((repo_root / "params.yaml").read_text())
    p = merge(base, load_profile(repo_root / "infra/profiles" / profile)) if profile else base
    assert _untrained_evaluated(p) == []
    if profile:  # both run the paper's chain: both students from a detailed teacher, the adaptive model
        assert {"distill/fast", "distill/detailed", "adaptive"} <= set(p["evaluate"]["models"])


def test_untrained_evaluated_names_the_mismatch():
    p = {
        "evaluate": {"models": ["sft", "distill/fast", "distill/detailed", "adaptive"]},
        "distill": {"modes": ["fast", "detailed"]},
        "sft": {"mode": "fast"},
        "adaptive": {"train": False},
    }
    assert _untrained_evaluated(p) == ["distill/detailed", "adaptive"]
