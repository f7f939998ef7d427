"""The ego's route-level decisions: NAVSIM driving command, relative trajectories, and the IDM reference proposal.

The ego's moment-to-moment driving is the reactive planner shared with every agent
(:func:`autodrive_p3.world.agents.plan_accel`: IDM against leaders, crossing / oncoming actors predicted into the
corridor, red lights, curvature). Here:

* :func:`driving_command`: NAVSIM's one-hot (left, forward, right, unknown) from the route 20 m ahead.
* :func:`relative_poses`: global poses -> (x forward, y left, heading) relative to a rear-axle pose.
* :func:`idm_reference`: a PDM-Closed-like reference proposal: the same planner driving the route centreline at
  the speed limit in the *logged* (non-reactive) world, 4 s at 0.1 s, sampled at 0.5 s.

Example:
    >>> relative_poses(np.array([1.0, 1.0, np.pi / 2]), np.array([[1.0, 3.0, np.pi / 2]])).round(6).tolist()
    [[2.0, 0.0, 0.0]]
"""

from __future__ import annotations

import math

import numpy as np

from autodrive_p3.frames import wrap_angle
from autodrive_p3.world.agents import PREDICT_S, Actor, WorldState, curvature_speed, plan_accel, step_actor
from autodrive_p3.world.roads import Polyline
from autodrive_p3.world.scenario import Scene
from autodrive_p3.world.sim import DT, SimLog

COMMAND_LOOKAHEAD_M = 20.0
COMMAND_LATERAL_M = 2.0


def relative_poses(origin: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """float[N, 3] global (x, y, yaw) -> relative to rear-axle pose ``origin`` (x forward, y left, heading)."""
    poses = np.asarray(poses, float)
    c, s = math.cos(origin[2]), math.sin(origin[2])
    dx, dy = poses[:, 0] - origin[0], poses[:, 1] - origin[1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(poses[:, 2] - origin[2])], axis=1)


def driving_command(route: Polyline, s: float, pose: np.ndarray) -> list[int]:
    """One-hot (left, forward, right, unknown): lateral offset of the route point 20 m ahead, +-2 m thresholds."""
    ahead = route.pose(float(min(s + COMMAND_LOOKAHEAD_M, route.length)))
    lateral = relative_poses(pose, ahead[None])[0, 1]
    if lateral >= COMMAND_LATERAL_M:
        return [1, 0, 0, 0]
    if lateral <= -COMMAND_LATERAL_M:
        return [0, 0, 1, 0]
    return [0, 1, 0, 0]


def idm_reference(scene: Scene, log: SimLog, k: int, horizon_s: float = 4.0, dt_out: float = 0.5) -> np.ndarray:
    """float[8, 3] reference proposal from step ``k``: relative poses at 0.5 s (x forward, y left, heading)."""
    ego = scene.ego
    ref = Actor(
        "ref", ego.cls, ego.length, ego.width, ego.height, ego.path, float(log.ego_s[k]), float(log.ego_v[k]),
        float(scene.extras["speed_limit"]), stop_lines=list(ego.stop_lines), centre_offset=ego.centre_offset,
    )  # fmt: skip
    vcurve = curvature_speed(ego.path)
    dims = log.dims[:, :2]
    n = int(round(horizon_s / DT))
    every = int(round(dt_out / DT))
    ahead = np.round(np.array(PREDICT_S) / DT).astype(int)
    out = []
    for step in range(n):
        j = min(k + step, len(log.t) - 1)
        # The logged world is replayed; what the others will do is read from the log (non-reactive).
        future = log.pose[np.minimum(j + ahead, len(log.t) - 1), :, :2].transpose(1, 0, 2)
        world = WorldState(log.pose[j], log.vel[j], dims, future)
        states = {lid: st[j] for lid, st in log.lights.items()}
        step_actor(ref, plan_accel(ref, 0, world, states, vcurve), log.t[j], DT)
        if (step + 1) % every == 0:
            out.append(ego.path.pose(ref.s))
    return relative_poses(log.ego_rear[k], np.array(out))
