"""Params profiles: validated against the schema, printed as `dvc exp run -S` overrides."""

from __future__ import annotations

import pytest
import yaml

from autodrive_p3.config import ConfigError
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
