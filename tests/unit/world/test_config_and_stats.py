"""World params: strict checks, the paper-scale switch; frame statistics at their thresholds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml

from autodrive_p3.config import ConfigError, Params, from_dict
from autodrive_p3.world.build import navsim_splits, resolved
from autodrive_p3.world.stats import frame_command, summarise


def _raw(repo_root):
    return yaml.safe_load((repo_root / "params.yaml").read_text())


@pytest.mark.parametrize(
    "path, value, message",
    [
        (("world", "nuscenes", "command_mix"), {"left": 1.0}, "command_mix"),  # all four intentions are required
        (("world", "nuscenes", "lanes_max"), 4, "lanes_min <= lanes_max <= 3"),  # at most 3 lanes per direction
        (("world", "navsim", "keyframes"), 10, "keyframes >= 14"),  # a NAVSIM token needs 3 + 1 + 10 frames
        (("world", "scale"), "huge", "world.scale"),  # only default | paper
        (("world", "version"), "p3synth", "v1.0-"),  # the devkit's version naming
    ],
)
def test_bad_world_params_name_the_key(repo_root, path, value, message):
    raw = _raw(repo_root)
    node = raw
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    with pytest.raises(ConfigError, match=message):
        from_dict(Params, raw, "")


def test_paper_scale_gives_the_papers_sizes(repo_root):
    cfg = from_dict(Params, _raw(repo_root), "").world
    paper = dataclasses.replace(cfg, scale="paper")
    nus, nav = resolved(paper, "nuscenes"), resolved(paper, "navsim")
    assert (nus.scenes, nus.keyframes, nav.scenes) == (850, 40, 1382)
    assert round(nus.scenes * nus.test_fraction) == 150
    assert resolved(cfg, "nuscenes") == cfg.nuscenes  # default: unchanged
    assert navsim_splits(1382, nav.test_fraction).count("test") == 136


class _Log:
    """Just the fields frame_command reads: rear-axle poses every 0.1 s."""

    def __init__(self, end_xy):
        n = 31
        self.t = np.arange(n) * 0.1
        self.ego_rear = np.zeros((n, 3))
        self.ego_rear[:, 0] = np.linspace(0, end_xy[0], n)
        self.ego_rear[:, 1] = np.linspace(0, end_xy[1], n)


@pytest.mark.parametrize(
    "end, command",
    [
        ((20.0, 0.0), "straight"),  # straight ahead
        ((20.0, -2.0), "right"),  # 2 m to the right at 3 s: right (threshold inclusive)
        ((20.0, 1.99), "straight"),  # just under 2 m to the left
        ((20.0, 2.0), "left"),  # 2 m to the left
        ((0.5, 0.0), "stop"),  # under 1 m in 3 s
        ((1.0, 0.0), "straight"),  # exactly 1 m is moving
    ],
)
def test_frame_command_thresholds(end, command):
    assert frame_command(_Log(end), 0, 6) == command


def test_summarise_shares_and_mean():
    out = summarise(
        "x", [{"commands": ["stop", "left"], "key_objects": [1, 2]}, {"commands": ["stop"], "key_objects": [0]}]
    )
    assert out["x_command_stop"] == pytest.approx(2 / 3) and out["x_key_objects_per_frame"] == pytest.approx(1.0)
    assert out["x_usable_frames"] == 3
