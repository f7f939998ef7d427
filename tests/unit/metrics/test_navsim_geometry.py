"""PDM geometry at its box margins: navsim v2 drops the tracks whose box touches the initial ego box (non-reactive
log replay), v1 keeps every track. Ego: the Pacifica, 5.176 x 2.297 m, centre 1.461 m ahead of the rear axle at
(0, Y0), heading +x; the test object is 4.5 x 2 m, heading +x (tests/unit/metrics/pdms_scenes.py)."""

from __future__ import annotations

import pytest

from autodrive_p3.metrics import pdms
from tests.unit.metrics.pdms_scenes import Y0, base_case, obj

EGO_LEFT = Y0 + 2.297 / 2  # the ego box's left side
EGO_FRONT = 1.461 + 5.176 / 2  # the ego box's front, from the rear axle

# (id, object centre x, y, kept in the v2 observation)
T0_OVERLAP = [
    ("beside, 1 mm into the ego box", 0.0, EGO_LEFT + 1.0 - 0.001, False),
    ("beside, sides touching: intersects, dropped", 0.0, EGO_LEFT + 1.0, False),
    ("beside, 1 mm clear", 0.0, EGO_LEFT + 1.0 + 0.001, True),
    ("ahead, 1 mm into the front", EGO_FRONT + 2.25 - 0.001, Y0, False),
    ("ahead, rear touching the front: dropped", EGO_FRONT + 2.25, Y0, False),
    ("ahead, 1 mm clear", EGO_FRONT + 2.25 + 0.001, Y0, True),
]


@pytest.mark.parametrize(("name", "x", "y", "kept"), T0_OVERLAP, ids=[c[0] for c in T0_OVERLAP])
def test_v2_drops_tracks_overlapping_the_ego_at_t0(name, x, y, kept):
    geom = pdms.geometry(base_case(objects=[obj("a", x, y)]))
    assert ("a" in geom.observation("v2").tokens) is kept
    assert geom.observation("v1").tokens == ["a"]  # v1 keeps every track
