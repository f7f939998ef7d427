"""navsim_geometry's functions one at a time: the ego footprint at a heading, its checks, the map-area flags, the
bounding-box prefilter, the route centreline and the v2 removal at t0 away from heading 0 (the box-margin table at
heading 0 is test_navsim_geometry.py). Scene: tests/unit/metrics/pdms_scenes.py (lanes L0 y in [-3.5, 0], L1 [0, 3.5],
L2 [3.5, 7]; ego 5.176 x 2.297 m, centre 1.461 m ahead of the rear axle)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import shapely

from autodrive_p3.metrics import navsim_geometry as ng
from autodrive_p3.metrics import navsim_sim as sim
from autodrive_p3.metrics import pdms
from tests.unit.metrics.pdms_scenes import Y0, base_case, obj, rect, straight

HALF_LENGTH, HALF_WIDTH, CENTRE_AHEAD = 5.176 / 2, 2.297 / 2, 1.461  # the Pacifica (navsim get_pacifica_parameters)


def _states(*rows: tuple[float, float, float]) -> np.ndarray:
    """(1, T, 11) rear-axle states at (x, y, heading), everything else 0."""
    out = np.zeros((1, len(rows), 11))
    for t, (x, y, h) in enumerate(rows):
        out[0, t, [sim.X, sim.Y, sim.H]] = x, y, h
    return out


def _expected_corners(x: float, y: float, h: float) -> np.ndarray:
    """FL, RL, RR, FR and centre of the ego whose rear axle is at (x, y), heading h: written out, not computed by
    the module's rotation."""
    fwd, left = np.array([math.cos(h), math.sin(h)]), np.array([-math.sin(h), math.cos(h)])
    c = np.array([x, y]) + CENTRE_AHEAD * fwd
    return np.array(
        [
            c + HALF_LENGTH * fwd + HALF_WIDTH * left,  # FL
            c - HALF_LENGTH * fwd + HALF_WIDTH * left,  # RL
            c - HALF_LENGTH * fwd - HALF_WIDTH * left,  # RR
            c + HALF_LENGTH * fwd - HALF_WIDTH * left,  # FR
            c,  # centre
        ]
    )


def test_observation_is_memoised():
    geom = ng.build(base_case(objects=[obj("a", 30.0, Y0)]))
    v2 = geom.observation("v2")
    assert geom.observation("v2") is v2  # built once per version, then read from the memo
    assert geom.observation("v1") is geom.observation("v1")
    assert geom.observation("v1") is not v2


@pytest.mark.parametrize("heading", [0.0, 0.6, -2.5, math.pi / 2])
def test_ego_coords_at_a_heading(heading):
    coords = ng.ego_coords(_states((10.0, -3.0, heading)))
    assert coords.shape == (1, 1, 5, 2)
    np.testing.assert_allclose(coords[0, 0], _expected_corners(10.0, -3.0, heading), rtol=0, atol=1e-12)


def test_footprint_polygon_is_the_ego_box():
    coords = ng.ego_coords(_states((10.0, -3.0, 0.6)))
    (poly,) = ng.footprints(coords)[0]
    expected = _expected_corners(10.0, -3.0, 0.6)
    ring = shapely.get_coordinates(poly.exterior)
    np.testing.assert_allclose(ring, expected[[0, 1, 2, 3, 0]], rtol=0, atol=1e-12)  # FL RL RR FR FL
    assert poly.is_valid
    assert poly.area == pytest.approx(5.176 * 2.297, abs=1e-9)


def test_footprints_of_an_empty_batch():
    assert ng.footprints(np.zeros((0, 41, 5, 2))).shape == (0, 41)  # no proposal: no polygon, no error


# (id, coordinate put into the front-left corner's x, the whole error message or None when accepted)
FOOTPRINT_BOUNDS = [
    ("NaN", math.nan, "ego footprint: non-finite coordinates"),
    ("-inf", -math.inf, "ego footprint: non-finite coordinates"),
    ("just over MAX_COORD_M", ng.MAX_COORD_M * (1 + 1e-15), "ego footprint: |coordinate| above 1e+07 m"),
    ("minus just over MAX_COORD_M", -ng.MAX_COORD_M * (1 + 1e-15), "ego footprint: |coordinate| above 1e+07 m"),
    ("exactly MAX_COORD_M: accepted (the bound is strict)", ng.MAX_COORD_M, None),
    ("exactly -MAX_COORD_M: accepted", -ng.MAX_COORD_M, None),
]


@pytest.mark.parametrize(("name", "value", "message"), FOOTPRINT_BOUNDS, ids=[c[0] for c in FOOTPRINT_BOUNDS])
def test_footprint_coordinate_checks(name, value, message):
    coords = ng.ego_coords(_states((0.0, 0.0, 0.0)))
    coords[0, 0, 0, 0] = value
    if message is None:
        assert shapely.get_coordinates(ng.footprints(coords)[0, 0])[0, 0] == value
    else:
        with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
            ng.footprints(coords)


def test_multiple_lanes_rule():
    # L0 and L1 as in pdms_scenes, plus a lane connector C9 over the left half of L0 at x in [40, 60]
    case = base_case()
    case["map"].append({"id": "C9", "layer": "LANE_CONNECTOR", "polygon": rect(40, 60, -1.75, 0.0)})
    geom = ng.build(case)
    states = _states(
        (0.0, Y0, 0.0),  # inside L0 only: one lane
        (0.0, 0.0, 0.0),  # across the L0 / L1 line: two corners in each, in several lanes
        (0.0, -3.5, 0.0),  # half off the road on the right: two corners in L0 and none in any other lane
        (45.0, Y0, 0.0),  # all four corners in L0, the two left ones also in C9: inside one lane, not several
    )
    areas = ng.ego_areas(geom, states, ng.ego_coords(states))
    assert areas.multiple_lanes.tolist() == [[False, True, False, False]]
    assert areas.non_drivable.tolist() == [[False, False, True, False]]
    # containment is strict: a centre on the L0 / L1 line or on the road edge is within no lane: oncoming
    assert areas.oncoming.tolist() == [[False, True, True, False]]


def _boxes_observation(polys: list[shapely.Polygon]) -> ng.Observation:
    n = len(polys)
    return ng.Observation(
        step=np.zeros(n, dtype=int),
        track=np.arange(n),
        polygons=np.array(polys, dtype=object),
        bounds=shapely.bounds(np.array(polys, dtype=object)),
        centre=np.zeros((n, 2)),
        tokens=[f"o{i}" for i in range(n)],
        is_agent=np.ones(n, dtype=bool),
        stopped=np.ones(n, dtype=bool),
    )


# (id, ego box, object box, intersects): axis-aligned boxes with exact coordinates (xmin, ymin, xmax, ymax)
PAIRS = [
    ("object to the right, sides touching", (0, 0, 4, 2), (4, 0, 6, 2), True),
    ("object to the left, sides touching", (0, 0, 4, 2), (-2, 0, 0, 2), True),
    ("object above, sides touching", (0, 0, 4, 2), (0, 2, 4, 4), True),
    ("object below, sides touching", (0, 0, 4, 2), (0, -2, 4, 0), True),
    ("object to the right, 1 mm clear", (0, 0, 4, 2), (4.001, 0, 6, 2), False),
    ("object below, 1 mm clear", (0, 0, 4, 2), (0, -2, 4, -0.001), False),
    ("overlapping, far up the y axis (y above every x)", (0, 100, 4, 102), (2, 101, 6, 103), True),
    ("overlapping, far along the x axis (x above every y)", (100, 0, 104, 2), (101, 1, 105, 3), True),
    ("bounding boxes overlap, polygons do not", (0, 0, 4, 2), "triangle", False),
]


def test_intersecting_pairs():
    ego = [shapely.box(*c[1]) for c in PAIRS]
    # the triangle's bounding box (3.5, 1.5)-(5, 3) overlaps the ego box's corner, the triangle itself does not
    objects = [
        shapely.Polygon([(3.5, 3), (5, 1.5), (5, 3)]) if c[2] == "triangle" else shapely.box(*c[2]) for c in PAIRS
    ]
    ego_polys = np.array(ego, dtype=object)
    idx = np.arange(len(PAIRS))
    hit = ng.intersecting_pairs(ego_polys, shapely.bounds(ego_polys), idx, _boxes_observation(objects), idx)
    assert dict(zip([c[0] for c in PAIRS], hit.tolist(), strict=True)) == {c[0]: c[3] for c in PAIRS}


# (id, centreline [x, y, heading] rows, the line's expected (x, y) points)
CENTRELINES = [
    ("two points", [[-50, Y0, 0.0], [100, Y0, 0.0]], [[-50, Y0], [100, Y0]]),
    ("diagonal, 1 m steps in x and y", [[k, k, math.pi / 4] for k in range(4)], [[k, k] for k in range(4)]),
    (
        "a point repeated with another heading: kept once",
        [[0, Y0, 0.0], [10, Y0, 0.0], [10, Y0, 0.5], [20, Y0, 0.0]],
        [[0, Y0], [10, Y0], [20, Y0]],
    ),
    ("collapsed to one point: that point twice", [[5, Y0, 0.0], [5, Y0, 0.1], [5, Y0, 0.2]], [[5, Y0], [5, Y0]]),
]


@pytest.mark.parametrize(("name", "rows", "points"), CENTRELINES, ids=[c[0] for c in CENTRELINES])
def test_centreline(name, rows, points):
    line = ng.build(base_case(centerline=rows)).centerline
    assert not line.has_z  # (x, y) only: the heading column is not a z
    assert shapely.get_coordinates(line).tolist() == points
    assert shapely.is_prepared(line)  # prepared once here for the per-trajectory distance queries


# GEOS flags the zero-length line ("invalid value encountered" in line_locate_point and distance), yet returns the
# distance to its point and a position of 0 on it
@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_collapsed_centreline_scores():
    # every centreline point equal (a valid case: >= 2 rows): progress along it is 0, so EP is 1 (best progress
    # under 5 m), and the ego, 10 m/s along +x from the point, is more than 0.5 m off it for 2 s: LK fails
    case = base_case(centerline=[[0.0, Y0, 0.0], [0.0, Y0, 0.0]])
    row = pdms.score(case, straight(10.0), "v2")
    assert row["ep"] == 1.0
    assert row["lk"] == 0.0


def test_red_lights_only_on_route_connectors():
    case = base_case(
        red_lights=[
            {"lane_connector_id": "C0", "steps": [3, 4]},  # on the route, a connector: kept
            {"lane_connector_id": "C1", "steps": [5]},  # a connector off the route: dropped
            {"lane_connector_id": "L0", "steps": [6]},  # on the route but a lane, not a connector: dropped
        ]
    )
    case["map"].append({"id": "C1", "layer": "LANE_CONNECTOR", "polygon": rect(90, 110, 3.5, 7.0)})
    (light,) = ng.build(case).red_lights
    assert shapely.equals(light[0], shapely.polygons(rect(90, 110, -3.5, 0.0)))
    assert light[1] == frozenset({3, 4})


# the t0 removal of v2 (test_navsim_geometry.py) with the ego and the object turned by HEADING: (id, object centre
# offset from the ego box centre along the heading and to its left [m], kept)
HEADING = 0.8
T0_TURNED = [
    ("beside, 1 mm into the ego box", 0.0, HALF_WIDTH + 1.0 - 0.001, False),
    ("beside, 1 mm clear", 0.0, HALF_WIDTH + 1.0 + 0.001, True),
    ("ahead, 1 mm into the front", HALF_LENGTH + 2.25 - 0.001, 0.0, False),
    ("ahead, 1 mm clear", HALF_LENGTH + 2.25 + 0.001, 0.0, True),
]


@pytest.mark.parametrize(("name", "ahead", "left", "kept"), T0_TURNED, ids=[c[0] for c in T0_TURNED])
def test_v2_t0_removal_at_a_heading(name, ahead, left, kept):
    fwd, lft = np.array([math.cos(HEADING), math.sin(HEADING)]), np.array([-math.sin(HEADING), math.cos(HEADING)])
    rear = np.array([3.0, -2.0])
    x, y = rear + CENTRE_AHEAD * fwd + ahead * fwd + left * lft
    case = base_case(objects=[obj("a", float(x), float(y), heading=HEADING)])
    case["ego"].update(x=float(rear[0]), y=float(rear[1]), heading=HEADING)
    geom = ng.build(case)
    assert ("a" in geom.observation("v2").tokens) is kept
    assert geom.observation("v1").tokens == ["a"]


def test_v2_t0_removal_reads_the_first_state():
    left = Y0 + HALF_WIDTH + 1.0  # an object centre this far left has its right side on the ego's left side
    objects = [
        obj("leaving", 0.0, left - 0.001, vy=1.0),  # 1 mm into the ego box at t0, 10 cm clear at step 1: removed
        obj("arriving", 0.0, left + 0.001, vy=-1.0),  # 1 mm clear at t0, 10 cm into the ego box at step 1: kept
    ]
    assert ng.build(base_case(objects=objects)).observation("v2").tokens == ["arriving"]


def test_v2_keeps_objects_first_seen_after_t0():
    # nothing at t0, so nothing can overlap the ego then: the object seen from step 5 on stays
    geom = ng.build(base_case(objects=[obj("late", 30.0, Y0, steps=range(5, 51)), obj("now", 50.0, Y0, steps=[10])]))
    assert geom.observation("v2").tokens == ["late", "now"]


def test_an_empty_map():
    # a valid case may list no map polygons: every flag array is empty (and bool), and the ego is then off the
    # drivable area (DAC 0) and off every on-route lane (oncoming: DDC 0) throughout
    case = base_case(map=[], route_lane_ids=[])
    geom = ng.build(case)
    for flags in (geom.drivable, geom.lane, geom.route_lane, geom.intersection):
        assert flags.dtype == bool and flags.shape == (0,)
    row = pdms.score(case, straight(10.0), "v2")
    assert row == {
        "nc": 1.0,
        "dac": 0.0,
        "ddc": 0.0,
        "tlc": 1.0,
        "ep": 1.0,
        "ttc": 1.0,
        "lk": 1.0,
        "hc": 1.0,
        "score": 0.0,
    }
