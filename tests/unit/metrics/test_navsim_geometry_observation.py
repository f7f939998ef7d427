"""navsim_geometry's per-version observation: which object states it keeps (v1 steps 0..50, v2 0..40, inclusive),
the stopped flags (nuPlan is_track_stopped: speed <= 0.05 m/s at the first kept step; every non-agent is stopped),
and the arrays' shapes and dtypes, the same whether the observation holds boxes or none. Scene:
tests/unit/metrics/pdms_scenes.py; the objects sit far from the ego, so v2's removal at t0 drops none."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from autodrive_p3.metrics import navsim_geometry as ng
from tests.unit.metrics.pdms_scenes import Y0, base_case, obj


def _observation(version: str, objects: list[dict]) -> ng.Observation:
    return ng.build(base_case(objects=objects)).observation(version)


@pytest.mark.parametrize(("version", "last"), [("v1", 50), ("v2", 40)])
def test_last_observed_step_is_inclusive(version, last):
    obs = _observation(version, [obj("a", 30.0, Y0, steps=range(last - 1, 51))])
    assert obs.step.tolist() == list(range(last - 1, last + 1))  # ..., last - 1, last: kept; last + 1 on: not


def test_a_track_seen_only_after_the_last_step_is_skipped():
    # "late" has no state up to step 40, so v2 leaves it out; the tracks listed after it are still read
    objects = [obj("early", 30.0, Y0, steps=[0]), obj("late", 40.0, Y0, steps=[45, 50]), obj("next", 50.0, Y0)]
    assert _observation("v2", objects).tokens == ["early", "next"]
    assert _observation("v1", objects).tokens == ["early", "late", "next"]


# (id, type, vx, vy at the first kept step [m/s], stopped)
STOPPED = [
    ("vehicle at 0.05 m/s: stopped (<=)", "VEHICLE", 0.05, 0.0, True),
    ("vehicle just over 0.05 m/s", "VEHICLE", 0.0501, 0.0, False),
    ("pedestrian standing", "PEDESTRIAN", 0.0, 0.0, True),
    ("bicycle 0.04 forward, 0.04 sideways: 0.057 m/s", "BICYCLE", 0.04, 0.04, False),
    ("traffic cone moving: not an agent, so stopped", "TRAFFIC_CONE", 3.0, 0.0, True),
    ("generic object at rest", "GENERIC_OBJECT", 0.0, 0.0, True),
]


@pytest.mark.parametrize("version", ["v1", "v2"])
def test_stopped_flags(version):
    objects = [
        obj(f"o{i}", 20.0 + 10.0 * i, Y0, vx=vx, vy=vy, kind=kind) for i, (_, kind, vx, vy, _) in enumerate(STOPPED)
    ]
    obs = _observation(version, objects)
    assert dict(zip([c[0] for c in STOPPED], obs.stopped.tolist(), strict=True)) == {c[0]: c[4] for c in STOPPED}
    assert obs.is_agent.tolist() == [True, True, True, True, False, False]


def _check_arrays(obs: ng.Observation, k: int, n: int) -> None:
    """k boxes of n tracks: the shapes and dtypes Observation documents."""
    assert obs.step.shape == (k,) and obs.step.dtype.kind == "i"
    assert obs.track.shape == (k,) and obs.track.dtype.kind == "i"
    assert obs.polygons.shape == (k,) and obs.polygons.dtype == object
    assert obs.bounds.shape == (k, 4) and obs.bounds.dtype == np.float64
    assert obs.centre.shape == (k, 2) and obs.centre.dtype == np.float64
    assert len(obs.tokens) == n
    assert obs.is_agent.shape == (n,) and obs.is_agent.dtype == bool
    assert obs.stopped.shape == (n,) and obs.stopped.dtype == bool


@pytest.mark.parametrize(
    "objects",
    [
        [],  # no objects at all
        [obj("late", 30.0, Y0, steps=[45, 50])],  # v2: the only track is seen after step 40
        [obj("on the ego", 1.5, Y0)],  # v2: the only track overlaps the ego at t0 and is removed
    ],
    ids=["no objects", "only after the last step", "only one removed at t0"],
)
def test_an_empty_v2_observation_has_the_arrays_of_a_full_one(objects):
    _check_arrays(_observation("v2", objects), 0, 0)


def test_observation_arrays_and_bounds():
    # headings all round: the bounds are each box's own xmin, ymin, xmax, ymax, whichever corner holds them
    objects = [
        obj(f"h{i}", 20.0 + 10.0 * i, Y0 + 5.0 * (i % 3), heading=h, steps=[0, 7])
        for i, h in enumerate([0.0, 0.5, math.pi / 2, 2.0, math.pi, -2.5, -math.pi / 2, -0.3])
    ]
    obs = _observation("v2", objects)
    _check_arrays(obs, 16, 8)
    np.testing.assert_array_equal(obs.bounds, shapely.bounds(obs.polygons))
    assert obs.track.tolist() == [i // 2 for i in range(16)] and obs.step.tolist() == [0, 7] * 8
    np.testing.assert_array_equal(obs.centre, [[20.0 + 10.0 * (i // 2), Y0 + 5.0 * ((i // 2) % 3)] for i in range(16)])
