"""The ego's future is caused by what it sees: it stops for a blocking vehicle, a red light, a crossing pedestrian,
and turns where its route turns (each against a control scene without the cause)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autodrive_p3.world.agents import Actor
from autodrive_p3.world.ego import driving_command
from autodrive_p3.world.roads import Polyline, intersection_road, linear_road
from autodrive_p3.world.scenario import EGO, Scene
from autodrive_p3.world.sim import simulate

E = EGO["nuscenes"]


def _ego(path: Polyline, s: float, v: float, stop_lines=()) -> Actor:
    return Actor("ego", "car", E["length"], E["width"], E["height"], path, s, v, 12.0,
                 stop_lines=list(stop_lines), centre_offset=E["centre_offset"])  # fmt: skip


def _front(log, i: int = -1) -> float:
    return float(log.ego_s[i]) + E["centre_offset"] + E["length"] / 2


def _straight_scene(extra: list[Actor], duration: float = 15.0) -> Scene:
    m = linear_road(1, 240.0, 0.0, False, 12.0)
    lane = next(lid for lid, ln in m.lanes.items() if ln.path.xy[0, 0] < 0)  # the +x lane starts at x = -80
    ego = _ego(m.lanes[lane].path, 20.0, 10.0)
    return Scene("t", m, [ego, *extra], [lane], "straight", "test", duration, {"speed_limit": 12.0, "buildings": []})


@pytest.mark.parametrize("blocked", [True, False])
def test_ego_stops_behind_a_blocking_vehicle(blocked):
    scene = _straight_scene([])
    if blocked:  # a broken-down car in the ego lane 60 m ahead
        scene.actors.append(Actor("car", "car", 4.6, 1.9, 1.6, scene.ego.path, 95.0, 0.0, 0.0, "stopped"))
    log = simulate(scene)
    if blocked:
        assert log.ego_v[-1] < 0.1
        assert 0.5 < (95.0 - 2.3) - _front(log) < 6.0  # at rest a few metres behind the car's rear
    else:
        assert log.ego_v[-1] > 9.0 and _front(log) > 100.0


def _junction_scene(turn: str, phase_red: bool) -> Scene:
    # Green 12 s, yellow 3 s, red 17 s; phase chosen so the ego's signal (west arm, tl2) is red or green for 12 s.
    cycle = (12.0, 3.0, 17.0)
    m = intersection_road(1, 120.0, False, 12.0, cycle, phase=-20.0 if phase_red else 0.0)
    start = next(lid for lid, ln in m.lanes.items()
                 if ln.layer == "LANE" and ln.path.xy[0, 0] < -100 and ln.path.xy[-1, 0] < ln.path.xy[0, 0] + 200
                 and abs(ln.path.yaw[0]) < 0.1)  # fmt: skip
    conn = next(c for c in m.lanes[start].successors if m.lanes[c].turn == turn)
    route = [start, conn, m.lanes[conn].successors[0]]
    s_line = m.lanes[start].path.length
    ego = _ego(m.route_path(route), s_line - 60.0, 10.0, [(s_line, "tl2")])
    return Scene("j", m, [ego], route, turn, "test", 12.0, {"speed_limit": 12.0, "buildings": []})


@pytest.mark.parametrize("red", [True, False])
def test_ego_stops_at_a_red_light_and_passes_on_green(red):
    scene = _junction_scene("straight", phase_red=red)
    assert scene.map.lights["tl2"].state(0.0) == ("red" if red else "green")
    s_line = scene.ego.stop_lines[0][0]
    log = simulate(scene)
    if red:
        assert log.ego_v[-1] < 0.1 and s_line - 4.0 < _front(log) <= s_line + 0.5
    else:
        assert _front(log) > s_line + 20.0


@pytest.mark.parametrize("turn, sign", [("left", 1.0), ("right", -1.0), ("straight", 0.0)])
def test_ego_turns_where_its_route_turns_and_the_command_says_so(turn, sign):
    scene = _junction_scene(turn, phase_red=False)
    log = simulate(scene)
    dyaw = (log.ego_rear[-1, 2] - log.ego_rear[0, 2] + math.pi) % (2 * math.pi) - math.pi
    assert dyaw == pytest.approx(sign * math.pi / 2, abs=0.15)
    commands = {
        tuple(driving_command(scene.ego.path, float(log.ego_s[k]), log.ego_rear[k])) for k in range(len(log.t))
    }
    expected = {"left": (1, 0, 0, 0), "right": (0, 0, 1, 0), "straight": (0, 1, 0, 0)}[turn]
    assert expected in commands
    if turn == "straight":
        assert commands == {expected}


@pytest.mark.parametrize("pedestrian", [True, False])
def test_ego_yields_to_a_crossing_pedestrian(pedestrian):
    scene = _straight_scene([])
    if pedestrian:  # walks slowly across the ego lane 30 m ahead, starting 3 m to its right
        x0 = float(scene.ego.path.pose(55.0)[0])
        y0 = float(scene.ego.path.xy[0, 1])
        walk = Polyline.from_points([[x0, y0 - 3.0], [x0, y0 + 12.0]])
        scene.actors.append(Actor("ped", "pedestrian", 0.6, 0.6, 1.75, walk, 0.0, 0.7, 0.7, "walk"))
    log = simulate(scene)
    if pedestrian:
        assert log.ego_v.min() < 1.0  # slows to (almost) a stop while the pedestrian is in its way
        gaps = np.hypot(*(log.pose[:, 0, :2] - log.pose[:, 1, :2]).T)
        assert gaps.min() > 2.0  # and never reaches them
    else:
        assert log.ego_v.min() > 9.0


@pytest.mark.parametrize("turn", ["left", "right"])
def test_reported_yaw_rate_follows_the_motion(turn):
    # the ego state written to CAN / NAVSIM logs: no yaw rate on the straight approach, the turn's heading change
    # recovered by integrating it (it used to spread the coming turn's curvature over the whole straight)
    log = simulate(_junction_scene(turn, phase_red=False))
    heading = np.unwrap(log.ego_rear[:, 2])
    straight = np.abs(heading - heading[0]) < 1e-3
    straight[np.argmax(~straight) - 10 :] = False  # leave the 1 s smoothing window before the turn out
    assert straight[:20].all() and np.abs(log.ego_yaw_rate[straight]).max() < 0.02
    turned = float(np.sum(log.ego_yaw_rate) * (log.t[1] - log.t[0]))
    assert turned == pytest.approx(heading[-1] - heading[0], abs=0.1)
