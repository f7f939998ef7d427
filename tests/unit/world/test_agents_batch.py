"""plan_accels (every decision of a step at once) gives plan_accel's floats, job by job (loop == vectorised).

Over the first 4 s of closed-loop scenes (intersections, queues, crossing pedestrians: every branch of the decision),
each step's batch, a batch mixing two worlds, far jobs (``others=False``) and a world without ``vru``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autodrive_p3.config import load_params
from autodrive_p3.evaluation.closed_loop import make_scene, scenario_knobs
from autodrive_p3.world.agents import (
    Fleet,
    _project_jobs,
    curvature_speed,
    idm_accel,
    plan_accel,
    plan_accels,
    step_actor,
)
from autodrive_p3.world.roads import Polyline
from autodrive_p3.world.sim import DT, FAR_M
from tests.factories import REPO_ROOT

PARAMS = load_params(REPO_ROOT / "params.yaml")


def _bits(values) -> list[str]:
    return [float(v).hex() for v in values]


@pytest.mark.parametrize("index", [1, 6])  # both yield inside a junction (the "committed" rule) within 1 s
def test_batched_decisions_equal_one_by_one(index):
    scene = make_scene(scenario_knobs(PARAMS), PARAMS.closed_loop.seed, index)
    actors = scene.actors
    vcurves = [curvature_speed(a.path) if a.behaviour == "drive" else None for a in actors]
    fleet, previous, n_jobs, interacting = Fleet(actors), [], 0, 0
    rng = np.random.default_rng(index)
    for k in range(40):
        t = k * DT
        lights = {lid: lt.state(t) for lid, lt in scene.map.lights.items()}
        world = fleet.state()
        far = np.hypot(*(world.poses[:, :2] - world.poses[0, :2]).T) > FAR_M
        jobs = [(a, i, world, lights, vcurves[i], bool(not far[i]) and rng.random() > 0.1)
                for i, a in enumerate(actors) if a.behaviour == "drive"]  # fmt: skip
        one_by_one = [plan_accel(*job) for job in jobs]
        assert _bits(plan_accels(jobs)) == _bits(one_by_one)
        if previous:  # two worlds in one batch (as the expert rollouts of several episodes would be)
            mixed = jobs[::2] + previous[1::2]
            assert _bits(plan_accels(mixed)) == _bits(plan_accel(*job) for job in mixed)
        bare = dataclasses.replace(world, vru=None)  # WorldState as ego.expert_plan builds it
        assert _bits(plan_accels([(*j[:2], bare, *j[3:]) for j in jobs])) == _bits(
            plan_accel(*j[:2], bare, *j[3:]) for j in jobs
        )
        n_jobs += len(jobs)
        free = [idm_accel(j[0].v, j[0].v0, 1e9, 0.0) for j in jobs]
        interacting += sum(acc < f - 1e-9 for acc, f in zip(one_by_one, free, strict=True))
        previous = jobs
        for i, a in enumerate(actors):
            step_actor(a, one_by_one[[j[1] for j in jobs].index(i)] if a.behaviour == "drive" else 0.0, t, DT)
    assert plan_accels([]) == []
    assert n_jobs > 100 and interacting > 10  # the decisions reacted to something (not only free-road IDM)


def test_flat_projection_equals_each_paths_own():
    # A one-segment path (extrapolates both ways), a bent path with a window inside it (clamped ends), a path whose
    # window holds its first and last segments; points before, beside and beyond each.
    rng = np.random.default_rng(0)
    paths = [
        Polyline.from_points([[0.0, 0.0], [30.0, 5.0]]),
        Polyline.from_points([[x, 0.02 * x * x] for x in np.linspace(0.0, 150.0, 60)]),
        Polyline.from_points([[0.0, 0.0], [10.0, 0.0], [20.0, 8.0], [20.0, 30.0]]),
    ]
    jobs = [(paths[0], 5.0), (paths[1], 60.0), (paths[2], 0.0), (paths[1], 0.0)]
    counts = [7, 9, 5, 6]
    pts = rng.uniform(-40.0, 160.0, size=(sum(counts), 2))
    for o in np.cumsum(counts) - counts:  # every job: two points before its path's start (all start at 0, 0)
        pts[o : o + 2] = [(-6.0, 1.0), (-15.0, -2.0)]
    s, d = _project_jobs(jobs, counts, pts)
    o = 0
    for (path, s_), n in zip(jobs, counts, strict=True):
        s1, d1 = path.project(pts[o : o + n], window=(s_ - 10.0, s_ + 100.0))
        assert _bits(s[o : o + n]) == _bits(s1) and _bits(d[o : o + n]) == _bits(d1)
        o += n
