"""Key-object rules: class mapping, 2D boxes, the key rule, object actions and ego commands at their thresholds."""

from __future__ import annotations

import numpy as np
import pytest

from autodrive_p3.data.keyobjects import (
    ActionRule,
    CommandRule,
    KeyObjectRule,
    clip_box,
    ego_command,
    key_reason,
    object_action,
    p3_class,
    project_box,
)

ACTION = ActionRule(stop_distance_m=1.0, turn_yaw_rad=0.35, lateral_m=2.0)
COMMAND = CommandRule(lateral_m=2.0, stop_distance_m=1.0)
KEY = KeyObjectRule(
    max_distance_m=40,
    min_visibility=2,
    min_box_px=4,
    corridor_half_width_m=2.0,
    corridor_ahead_m=10.0,
    approach_gap_m=3.0,
    vru_distance_m=10.0,
    max_objects=6,
)


@pytest.mark.parametrize(
    ("future", "expected"),
    [
        ([(0.99, 0.0, 0.0)], "stop"),  # just under the 1 m stop distance
        ([(1.0, 0.0, 0.0)], "straight"),  # exactly at it: moving
        ([(10.0, 1.99, 0.0)], "straight"),  # lateral just under 2 m
        ([(10.0, 2.0, 0.0)], "left"),  # lateral exactly 2 m to the left
        ([(10.0, -2.0, 0.0)], "right"),  # and to the right
        ([(10.0, 0.0, 0.35)], "left"),  # heading change exactly at the turn threshold
        ([(10.0, 0.0, -0.35)], "right"),
        ([(10.0, 0.0, 0.34)], "straight"),  # just under it
    ],
)
def test_object_action_thresholds(future, expected):
    assert object_action((0.0, 0.0, 0.0), future, ACTION, horizon_s=3.0, dt_s=3.0) == expected


def test_object_action_is_in_the_objects_own_frame():
    # Heading north (yaw pi/2), moving 10 m north and 3 m west = 3 m to its own left.
    assert object_action((5.0, 5.0, np.pi / 2), [(2.0, 15.0, np.pi / 2)], ACTION, dt_s=3.0) == "left"


def test_object_action_short_future_scales_stop_distance():
    # Annotated for 0.5 s only, 0.3 m: 0.3 >= 1.0 * (0.5 / 3) so it is moving.
    assert object_action((0, 0, 0), [(0.3, 0, 0)], ACTION) == "straight"
    assert object_action((0, 0, 0), [(0.1, 0, 0)], ACTION) == "stop"


@pytest.mark.parametrize(
    ("speed", "expected"),
    [(0.3, "stop"), (0.34, "straight"), (float("nan"), "stop")],  # 1 m / 3 s = 0.333 m/s; unknown speed: stop
)
def test_object_action_without_future_uses_speed(speed, expected):
    assert object_action((0, 0, 0), [], ACTION, speed=speed) == expected


@pytest.mark.parametrize(
    ("last", "expected"),
    [
        ((0.0, 0.99), "stop"),  # 0.99 m in 3 s: just under the 1 m stop distance
        ((0.0, 1.0), "straight"),  # exactly 1 m: moving (the stop test is strict)
        ((0.0, 1.01), "straight"),  # just over 1 m
        ((0.6, 0.8), "straight"),  # 1 m diagonally: the distance is Euclidean, not |y|
        ((1.999, 10.0), "straight"),  # x just under 2 m (x is to the right)
        ((2.0, 10.0), "right"),  # x = 2 m exactly: right (>=)
        ((2.001, 10.0), "right"),  # just over
        ((-1.999, 10.0), "straight"),  # x just inside -2 m
        ((-2.0, 10.0), "left"),  # x = -2 m exactly: left (<=)
        ((-2.001, 10.0), "left"),  # just beyond
    ],
)
def test_ego_command_thresholds(last, expected):
    assert ego_command([(0, 0)] * 5 + [last], COMMAND) == expected


@pytest.mark.parametrize(
    ("category", "label"),
    [
        ("vehicle.car", "car"),
        ("vehicle.bus.bendy", "bus"),
        ("vehicle.construction", "truck"),
        ("vehicle.emergency.police", "car"),
        ("human.pedestrian.child", "pedestrian"),
        ("vehicle.motorcycle", "motorcycle"),
        ("vehicle.cart", None),  # "vehicle.car" is a prefix of the name but not of a category path
        ("animal", None),
        ("movable_object.barrier", None),
    ],
)
def test_class_mapping(category, label):
    assert p3_class(category) == label


def test_project_box_clips_at_near_plane():
    k = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])
    # Camera frame, z forward: a 2x2 box from 2 m behind to 4 m in front. Cut at z = 0.1, its near face spans
    # x, y = +-1 m -> 50 +- 100 * 1 / 0.1 px.
    corners = np.array([[x, y, z] for z in (4.0, -2.0) for x, y in ((1, 1), (1, -1), (-1, -1), (-1, 1))]).T
    assert project_box(corners, k) == pytest.approx((-950.0, -950.0, 1050.0, 1050.0))
    assert project_box(corners - np.array([[0], [0], [10]]), k) is None  # entirely behind


def test_clip_box():
    assert clip_box((10, 10, 20, 20), 15, 100) == (10.0, 10.0, 15.0, 20.0)
    assert clip_box((20, 10, 30, 20), 15, 100) is None


@pytest.mark.parametrize(
    ("label", "pos", "future", "expected"),
    [
        ("car", (1.9, 15.0), [], "corridor"),  # inside the 2 m half width
        ("car", (2.1, 15.0), [], None),  # just outside
        ("car", (0.0, 25.0), [], "corridor"),  # beyond the path (20 m) but within the 10 m extension
        ("car", (0.0, 32.1), [], None),  # 2.1 m beyond the end of the extension
        ("car", (0.0, -5.0), [], None),  # behind the ego
        ("car", (6.0, 10.0), [(4.0, 10.0), (1.5, 10.0)], "corridor"),  # cuts into the corridor later
        ("car", (6.0, 3.0), [(5.0, 4.0), (4.0, 5.0)], None),  # never within 3 m of the ego's position at that step
        ("car", (6.0, 3.0), [(5.0, 4.0), (2.6, 9.0)], "approach"),  # 2.6 m right of the ego at step 2 (y = 8)
        ("pedestrian", (6.0, 5.0), [], "vru"),  # a vulnerable road user at 7.8 m
        ("pedestrian", (8.0, 8.0), [], None),  # at 11.3 m, beyond 10 m
    ],
)
def test_key_rule(label, pos, future, expected):
    ego_future = [(0.0, 4.0 * (k + 1)) for k in range(5)]  # straight ahead, 4 m per step
    assert key_reason(label, pos, future, ego_future, KEY) == expected
