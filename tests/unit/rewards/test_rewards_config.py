"""The ``rewards:`` params section: shipped defaults and strict checks."""

from __future__ import annotations

import pytest
import yaml

from autodrive_p3.config import ConfigError, RewardsConfig, from_dict, load_params


def test_shipped_defaults(repo_root):
    # the paper's 1:2:2:5 weights, IoU 0.5, the documented L2_max and the hard gate
    cfg = load_params(repo_root / "params.yaml").rewards
    w = cfg.weights
    assert (w.format, w.perception, w.prediction, w.planning) == (1.0, 2.0, 2.0, 5.0)
    assert (cfg.l2_max, cfg.iou_threshold, cfg.format_gate, cfg.pdms_version) == (5.0, 0.5, True, "v1")


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("iou_threshold", 0.0, "iou_threshold must be in"),  # a zero threshold would match disjoint boxes
        ("l2_max", -1.0, "l2_max must be > 0"),  # clip upper bound below 0
        ("pdms_version", "v3", "expected one of"),  # unknown NAVSIM version
        ("format_gate", "yes", "expected true or false"),  # YAML string instead of a bool
    ],
)
def test_bad_values(repo_root, key, value, message):
    raw = yaml.safe_load((repo_root / "params.yaml").read_text())["rewards"]
    raw[key] = value
    with pytest.raises(ConfigError, match=message):
        from_dict(RewardsConfig, raw, "rewards")


def test_negative_weight(repo_root):
    raw = yaml.safe_load((repo_root / "params.yaml").read_text())["rewards"]
    raw["weights"]["planning"] = -5
    with pytest.raises(ConfigError, match="weights.planning must be >= 0"):
        from_dict(RewardsConfig, raw, "rewards")
