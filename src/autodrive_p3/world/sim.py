"""Closed-loop simulation of a scene at 10 Hz: every driving actor (the ego too) re-plans every step.

The log keeps, per 0.1 s step, every actor's box centre pose, velocity and speed, the ego's rear-axle pose,
speed, acceleration, yaw rate and steering angle, and every traffic light's state. Key frames (2 Hz) are every
fifth step. Actors keep existing for the whole log; writers decide what is in range.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autodrive_p3.world.agents import Fleet, curvature_speed, plan_accels, step_actor
from autodrive_p3.world.scenario import EGO, Scene

DT = 0.1
KEYFRAME_EVERY = 5  # 2 Hz key frames on the 10 Hz simulation
FAR_M = 100.0  # traffic farther from the ego skips interaction checks (nothing there is annotated or scored)
AGENT_REPLAN_EVERY = 2  # agents re-plan at 5 Hz (a human-like reaction time), the ego at 10 Hz


@dataclass
class SimLog:
    """Simulation output. Shapes: T steps, N actors (index 0 = ego)."""

    t: np.ndarray  # float[T] seconds from the scene start
    ids: list[str]
    cls: list[str]
    behaviour: list[str]
    dims: np.ndarray  # float[N, 3] length, width, height
    pose: np.ndarray  # float[T, N, 3] box centre x, y, yaw (global)
    vel: np.ndarray  # float[T, N, 2] global velocity
    ego_rear: np.ndarray  # float[T, 3] rear-axle x, y, yaw
    ego_v: np.ndarray  # float[T]
    ego_a: np.ndarray  # float[T] longitudinal acceleration
    ego_yaw_rate: np.ndarray  # float[T]
    ego_steer: np.ndarray  # float[T] front wheel angle (rad, + = left)
    ego_s: np.ndarray  # float[T] arc length along the ego route
    lights: dict[str, list[str]]  # id -> state per step

    @property
    def keyframes(self) -> np.ndarray:
        return np.arange(0, len(self.t), KEYFRAME_EVERY)


def simulate(scene: Scene, extra_s: float = 0.0) -> SimLog:
    """Run ``scene`` for its duration plus ``extra_s`` seconds (e.g. the 5 s a NAVSIM metric case looks ahead)."""
    actors = scene.actors
    n_steps = int(round((scene.duration_s + extra_s) / DT))
    vcurves = [curvature_speed(a.path) if a.behaviour == "drive" else None for a in actors]
    ego = actors[0]
    wheel_base = next(e["wheel_base"] for e in EGO.values() if abs(e["length"] - ego.length) < 1e-6)
    T, N = n_steps, len(actors)
    pose = np.zeros((T, N, 3))
    vel = np.zeros((T, N, 2))
    rear = np.zeros((T, 3))
    ego_v, ego_a, ego_s = (np.zeros(T) for _ in range(3))
    lights = {k: [] for k in scene.map.lights}
    held = [0.0] * N
    fleet = Fleet(actors)
    for k in range(T):
        t = k * DT
        states = {lid: lt.state(t) for lid, lt in scene.map.lights.items()}
        for lid, st in states.items():
            lights[lid].append(st)
        world = fleet.state()
        pose[k], vel[k] = world.poses, world.vels
        rear[k] = ego.path.pose(ego.s)
        ego_v[k], ego_s[k] = ego.v, ego.s
        # Traffic far from the ego (beyond anything a camera or a metric case looks at) skips the interaction
        # checks; it still follows its lane, curvature and lights.
        far = np.hypot(*(world.poses[:, :2] - world.poses[0, :2]).T) > FAR_M
        replan = k % AGENT_REPLAN_EVERY == 0
        # Every decision of the step at once (each reads the world, not the others' decisions).
        plan = [i for i, a in enumerate(actors) if a.behaviour == "drive" and (i == 0 or replan)]
        accs = list(held)
        jobs = [(actors[i], i, world, states, vcurves[i], bool(not far[i])) for i in plan]
        for i, acc in zip(plan, plan_accels(jobs), strict=True):
            accs[i] = acc
        held = accs
        for a, acc in zip(actors, accs, strict=True):
            step_actor(a, acc, t, DT)
        ego_a[k] = ego.a
    yaw_rate, steer = ego_turn_rates(rear[:, 2], ego_v, wheel_base)
    return SimLog(
        t=np.arange(T) * DT,
        ids=[a.id for a in actors],
        cls=[a.cls for a in actors],
        behaviour=[a.behaviour for a in actors],
        dims=np.array([(a.length, a.width, a.height) for a in actors]),
        pose=pose,
        vel=vel,
        ego_rear=rear,
        ego_v=ego_v,
        ego_a=ego_a,
        ego_yaw_rate=yaw_rate,
        ego_steer=steer,
        ego_s=ego_s,
        lights=lights,
    )


def static_of(scene: Scene):
    """The pre-chunked ground and buildings of ``scene`` for :func:`autodrive_p3.world.render.render`."""
    from autodrive_p3.world.render import Obj, prepare_static

    blds = [Obj("building", *b, key=f"{scene.name}/b{i}") for i, b in enumerate(scene.extras["buildings"])]
    return prepare_static(scene.map, blds)


def objects_at(scene: Scene, log: SimLog, k: int):
    """Render objects (every actor but the ego, and the traffic lights) at simulation step ``k``."""
    from autodrive_p3.world.render import Obj

    objs = [
        Obj(log.cls[i], *log.pose[k, i].tolist(), *log.dims[i].tolist(), key=f"{scene.name}/{log.ids[i]}")
        for i in range(1, len(log.ids))
    ]
    for lid, lt in scene.map.lights.items():
        objs.append(
            Obj("traffic_light", lt.pose[0], lt.pose[1], lt.pose[2], 0.4, 0.4, 4.5, light_state=log.lights[lid][k])
        )
    return objs


def ego_turn_rates(yaw: np.ndarray, v: np.ndarray, wheel_base: float) -> tuple[np.ndarray, np.ndarray]:
    """Yaw rate (rad/s) and front-wheel angle (rad) of the ego from its simulated headings, float[T] each.

    Taken from the motion itself (central differences of the unwrapped heading, then a 1 s moving average, since the
    polyline's heading changes in steps at its vertices) rather than from the path's curvature at the ego's
    arc length: interpolating a polyline's vertex curvature spreads a coming turn over the whole straight before it
    (a -24 m/s^2 "lateral acceleration" on a straight road was seen that way).

    >>> yaw = np.linspace(0.0, 1.0, 41)                        # 1 rad over 4 s at 10 Hz: 0.25 rad/s
    >>> wz, steer = ego_turn_rates(yaw, np.full(41, 5.0), 2.5)
    >>> round(float(wz[20]), 3), round(float(steer[20]), 3)   # kappa = 0.25 / 5 = 0.05 1/m
    (0.25, 0.124)
    """
    wz = np.gradient(np.unwrap(yaw), DT) if len(yaw) > 1 else np.zeros_like(yaw)
    n = max(1, int(round(1.0 / DT)))
    if len(wz) >= n:
        pad = np.pad(wz, (n // 2, n - 1 - n // 2), mode="edge")
        wz = np.convolve(pad, np.ones(n) / n, mode="valid")
    kappa = wz / np.maximum(v, 0.5)
    return wz, np.arctan(wheel_base * kappa)
