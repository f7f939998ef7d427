"""The closed loop is real: the expert drives its routes cleanly, constant velocity runs red lights and rear-ends
queues, the tracked expert follows the world's own driver, episodes repeat byte for byte, bad params are named."""

from __future__ import annotations

import dataclasses
import json
from functools import lru_cache

import numpy as np
import pytest
import yaml

from autodrive_p3.config import ConfigError, load_params
from autodrive_p3.evaluation.baselines import BaselinePolicy
from autodrive_p3.evaluation.closed_loop import WARMUP_STEPS, check_seed, drive, make_scene, scenario_knobs
from autodrive_p3.evaluation.closed_loop_metrics import aggregate, episode_metrics
from autodrive_p3.policy.generate import Generation
from autodrive_p3.world.sim import simulate
from tests.factories import REPO_ROOT

PARAMS = load_params(REPO_ROOT / "params.yaml")
STOP_ONLY = {"left": 0.0, "right": 0.0, "stop": 1.0, "straight": 0.0}


def params_with(**closed_loop):
    return dataclasses.replace(PARAMS, closed_loop=dataclasses.replace(PARAMS.closed_loop, **closed_loop))


def metrics_of(policy, name, params, indices=None):
    run = drive(policy, name, params, "fast", indices=indices)
    return [episode_metrics(ep, params.closed_loop.penalties) for ep in run.episodes], run


@lru_cache(maxsize=4)
def stop_scene(cause: str) -> int:
    """The first stop-scene index whose cause is ``cause`` and whose ego arrives moving (not already waiting)."""
    knobs = scenario_knobs(params_with(command_mix=STOP_ONLY))
    for i in range(40):
        scene = make_scene(knobs, PARAMS.closed_loop.seed, i)
        if scene.cause == cause and scene.ego.v > 2.0:
            return i
    raise AssertionError(f"no moving {cause} scene in 40")


@pytest.fixture(scope="module")
def expert_run():
    return metrics_of(BaselinePolicy("gt"), "expert", PARAMS)  # the default 4 episodes: one per intention


def test_expert_completes_its_routes_without_infraction(expert_run):
    rows, _ = expert_run
    assert {r["intention"] for r in rows} == {"left", "right", "stop", "straight"}
    for r in rows:
        assert r["route_completion"] >= 0.95, r
        assert r["collisions_at_fault"] == 0 and r["red_light_violations"] == 0 and r["offroad_rate"] == 0.0, r
        assert r["fallbacks"] == 0 and r["comfort_rate"] == 1.0, r
    assert aggregate(rows)["driving_score"] >= 0.97


@pytest.mark.parametrize("cause", ["red_light", "lead_brakes"])
def test_constant_velocity_runs_red_lights_and_rear_ends_queues(cause):
    params = params_with(command_mix=STOP_ONLY)
    index = stop_scene(cause)
    (cv,), _ = metrics_of(BaselinePolicy("constant_velocity"), "constant_velocity", params, [index])
    (expert,), _ = metrics_of(BaselinePolicy("gt"), "expert", params, [index])
    if cause == "red_light":
        assert cv["red_light_violations"] >= 1
    else:  # the lead (the scene's cause, actor 1) braked to a stop in the ego lane: hit from behind, at fault
        assert any(c["actor"] == 1 and c["at_fault"] for c in cv["collision_events"]), cv["collision_events"]
    assert cv["driving_score"] < 0.75
    assert expert["red_light_violations"] == 0 and expert["collisions_at_fault"] == 0
    assert expert["driving_score"] >= 0.95


def test_tracked_expert_reproduces_the_world_drivers_path(expert_run):
    """The expert's 0.5 s replans, tracked by the PDM scorer's LQR + bicycle, against the world's IDM ego driving
    the same scene directly: within 0.8 m of the route laterally and 3 m along it after 10 s (measured: at most
    0.71 m on turns and 2.6 m, the tracker's speed lag, over the first 8 episodes)."""
    _, run = expert_run
    for ep in run.episodes:
        scene = make_scene(scenario_knobs(PARAMS), PARAMS.closed_loop.seed, ep.index)
        log = simulate(scene, extra_s=ep.n_steps * 0.1 - scene.duration_s)
        ours = ep.rec.ego[WARMUP_STEPS:, :2]
        s_ours, d_ours = ep.scene.ego.path.project(ours)
        assert np.abs(d_ours).max() < 0.8, ep.scene.cause
        s_ref = log.ego_s[WARMUP_STEPS:]
        assert np.abs(s_ours - s_ref).max() < 3.0, ep.scene.cause
        np.testing.assert_array_equal(ep.rec.ego[:WARMUP_STEPS, :2], log.ego_rear[:WARMUP_STEPS, :2])  # warm-up


def test_same_seed_same_episode_byte_for_byte(tmp_path):
    params = params_with(episodes=1, duration_s=4.0)
    runs = []
    for name in ("a", "b"):
        run = drive(BaselinePolicy("constant_velocity"), "cv", params, "fast", frames_dir=tmp_path / name,
                    render_episodes=1)  # fmt: skip
        (ep,) = run.episodes
        rows = episode_metrics(ep, params.closed_loop.penalties)
        frames = [p.read_bytes() for p in sorted((tmp_path / name / "cv").glob("*.jpg"))]
        runs.append((ep.rec.ego.tobytes(), ep.rec.poses.tobytes(), json.dumps(rows, sort_keys=True), frames))
    assert len(runs[0][3]) == 11  # 5.5 s at 2 Hz, warm-up included
    assert runs[0] == runs[1]


def test_another_seed_another_episode():
    a = make_scene(scenario_knobs(PARAMS), PARAMS.closed_loop.seed, 0)
    b = make_scene(scenario_knobs(PARAMS), PARAMS.closed_loop.seed + 1, 0)
    assert a.ego.path.xy.tobytes() != b.ego.path.xy.tobytes() or a.cause != b.cause


class Garbage:
    """A policy whose every answer is unparsable."""

    perceives = False

    def generate(self, samples, mode, progress=None):
        return [Generation(s.sample_id, "no tags here", 0.0, 0) for s in samples]


class Recording:
    """Constant velocity that records the sample ids of each generate call."""

    perceives = False

    def __init__(self):
        self.inner, self.calls = BaselinePolicy("constant_velocity"), []

    def generate(self, samples, mode, progress=None):
        self.calls.append([s.sample_id for s in samples])
        return self.inner.generate(samples, mode)


def test_policy_calls_are_batched_across_episodes_and_change_nothing():
    """Every decision round is one generate call with every episode's sample of that step; driving the episodes
    together gives each the bytes it gets alone."""
    params = params_with(episodes=2, duration_s=4.0)
    policy = Recording()
    together = drive(policy, "cv", params, "fast").episodes
    steps = [WARMUP_STEPS + 5 * j for j in range(8)]  # 4 s of control, a decision every 0.5 s
    assert policy.calls == [[f"cv/{i:04d}/{k:04d}" for i in (0, 1)] for k in steps]
    for ep in together:
        (alone,) = drive(BaselinePolicy("constant_velocity"), "cv", params, "fast", indices=[ep.index]).episodes
        assert (ep.rec.ego.tobytes(), ep.rec.poses.tobytes(), ep.rec.plans[-1][1].tobytes()) == (
            alone.rec.ego.tobytes(),
            alone.rec.poses.tobytes(),
            alone.rec.plans[-1][1].tobytes(),
        )


def test_unparsable_answers_fall_back_to_constant_velocity_and_are_counted():
    params = params_with(episodes=1, duration_s=4.0)
    (bad,), _ = metrics_of(Garbage(), "garbage", params)
    (cv,), _ = metrics_of(BaselinePolicy("constant_velocity"), "constant_velocity", params)
    assert bad["decisions"] == bad["fallbacks"] == 8
    assert aggregate([bad])["unparsable_rate"] == 1.0
    assert {k: v for k, v in bad.items() if k not in ("fallbacks",)} == {
        k: v for k, v in cv.items() if k not in ("fallbacks",)
    }


def test_scenario_seed_shared_with_training_is_refused():
    with pytest.raises(ConfigError, match=r"p\.yaml: closed_loop\.seed: 0 equals common\.seed"):
        check_seed(params_with(seed=PARAMS.common.seed), "p.yaml")


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"episodes": 0}, "closed_loop: seed must be >= 0, episodes >= 1"),
        ({"duration_s": 2.0}, "closed_loop: duration_s must be >= 4"),
        ({"policies": ["gt"]}, "closed_loop: policies: 'gt' is open-loop only"),
        ({"speed": 3}, "closed_loop.speed: unknown key"),
        ({"penalties": {"red_light": 1.5}}, "closed_loop.penalties: penalties.red_light must be in"),
        ({"seed": "x"}, "closed_loop.seed: expected an integer"),
    ],
)
def test_malformed_params_name_the_file_and_the_key(tmp_path, edit, message):
    raw = yaml.safe_load((REPO_ROOT / "params.yaml").read_text())
    raw["closed_loop"].update(edit)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError) as e:
        load_params(path)
    assert str(e.value).startswith(f"{path}: ") and message in str(e.value)
