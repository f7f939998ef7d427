"""The world's ego turns the way a car can: its logged path, tracked by NAVSIM's LQR + bicycle model, stays on the
drivable area and within the comfort limits (the logged human scored DAC 0 / comfort 0 on tight right turns when
connectors were cubic Beziers with 3.75 m radius and curvature was averaged over vertices, not metres)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autodrive_p3.config import load_params
from autodrive_p3.metrics import pdms
from autodrive_p3.world.agents import A_LAT, curvature_speed
from autodrive_p3.world.navsim_writer import log_name_of, write_log
from autodrive_p3.world.roads import Polyline, connector_path, curvature_path
from autodrive_p3.world.scenario import generate_scene
from autodrive_p3.world.sim import simulate


def test_curvature_reads_one_over_radius_whatever_the_vertex_spacing():
    for step in (0.5, 1.0, 2.0):
        arc = curvature_path((0.0, 0.0, 0.0), [(30.0, 0.0), (8.0 * math.pi / 2, -1 / 8.0), (30.0, 0.0)], step=step)
        k = arc.curvature()
        on_arc = (arc.s > 30.0 + step) & (arc.s < 30.0 + 8.0 * math.pi / 2 - step)
        np.testing.assert_allclose(k[on_arc], -1 / 8.0, rtol=1e-6)
        assert np.all(np.abs(k[arc.s < 30.0 - 1e-6]) < 1e-9)  # the straight before the turn reads straight


def test_a_lone_kink_reads_as_a_corner_of_window_radius():
    k = Polyline.from_points([[0.0, 0.0], [50.0, 0.0], [50.0, 50.0]]).curvature(window=3.0)
    np.testing.assert_allclose(k, [0.0, (math.pi / 2) / 3.0, 0.0])


def test_connector_meets_its_lanes_with_zero_curvature():
    c = connector_path((0.0, 0.0), 0.0, (10.0, -10.0), -math.pi / 2, step=0.25)
    np.testing.assert_allclose(c.xy[[0, -1]], [[0.0, 0.0], [10.0, -10.0]], atol=1e-9)
    np.testing.assert_allclose(c.yaw[[0, -2]], [0.0, -math.pi / 2], atol=0.02)
    k = np.abs(c.curvature())
    # the curvature ramps up from 0 at both ends (a cubic Bezier starts at ~half its peak)
    assert k[1] < 0.2 * k.max() and k[-2] < 0.2 * k.max()


def test_turn_speed_respects_the_peak_curvature_of_a_short_connector():
    # a 90-degree connector between two long straights (vertices 50 m apart there, ~1 m on the turn)
    turn = connector_path((0.0, 0.0), 0.0, (9.0, -9.0), -math.pi / 2)
    route = Polyline.concat([Polyline.from_points([[-50.0, 0.0], [0.0, 0.0]]), turn,
                         Polyline.from_points([[9.0, -9.0], [9.0, -59.0]])])  # fmt: skip
    peak = np.abs(connector_path((0.0, 0.0), 0.0, (9.0, -9.0), -math.pi / 2, step=0.05).curvature()).max()
    assert curvature_speed(route).min() <= 1.05 * math.sqrt(A_LAT / peak)


@pytest.fixture(scope="module")
def turn_cases(tmp_path_factory):
    navsim = load_params().world.navsim
    cases = []
    # right-turn logs 4-7 and left-turn log 3 (seed 0): the ones whose logged human failed comfort, DAC or TTC
    for intention, indices in (("right", (4, 5, 6, 7)), ("left", (3,))):
        mix = {"left": 0.0, "right": 0.0, "stop": 0.0, "straight": 0.0, intention: 1.0}
        knobs = dataclasses.replace(navsim, command_mix=mix, keyframes=20)
        for i in indices:
            scene = generate_scene(knobs, "navsim", 0, i, log_name_of(i))
            assert scene.intention == intention
            out = tmp_path_factory.mktemp("turns")
            _, cs = write_log(out, scene, simulate(scene), i, "trainval", 0, 32, 18, 1, 50)
            cases += [(intention, i, c) for c in cs]
    return cases


def test_the_logged_human_of_turn_scenes_is_drivable_and_comfortable(turn_cases):
    bad = []
    for intention, i, case in turn_cases:
        row = pdms.score(case, case["human_trajectory"], "v1")
        if min(row[k] for k in ("nc", "dac", "ttc", "comfort")) < 1.0:
            bad.append((intention, i, case["token"][:8], {k: row[k] for k in ("nc", "dac", "ttc", "comfort")}))
    assert len(turn_cases) == 35
    assert not bad, bad
