"""Closed-loop driving in the reactive synthetic world: the policy drives, the world reacts.

An *episode* is one held-out NAVSIM-style scene (:func:`autodrive_p3.world.scenario.generate_scene` with
``closed_loop.seed``, disjoint from ``common.seed`` that every training split is drawn from): a route with the
world's causes (red lights, queues, crossing pedestrians, turns). The episode runs at 10 Hz (``world.sim.DT``):

* **warm-up** (1.5 s, the prompt's 4-frame history): the world's own ego driver (IDM, ``world.agents``) drives, as
  in the logs the datasets are built from;
* **control** (``closed_loop.duration_s``): every 0.5 s the policy gets the rendered 4-frame clip, ego status,
  history and command built as ``data.navsim`` builds evaluation samples (:meth:`Episode.sample`); its answer is
  parsed with evaluation's rules (``evaluation.scoring.score_answer``: an unparsable answer falls back to constant
  velocity and is counted); the plan is tracked by NAVSIM's LQR tracker + kinematic bicycle
  (``metrics.navsim_sim.simulate_poses``, the PDM scorer's own functions) and its first 0.5 s is executed; the
  other agents react to where the ego really is (IDM, yielding, lights) and frames are rendered from that state.

The ``expert`` policy is the world's ego driver planning from the current state: its 4 s rollout (the same
planner, along the route, against the others' predicted motion) is the sample's ``future``, so it answers exactly
like the open-loop ``gt`` baseline answers the labels. The same rollout gives the ``stop`` command (less than
``build_data.command.stop_distance_m`` in 3 s), as the label future does in ``data.navsim``.

Policy calls are batched across episodes: every episode of a policy runs in lock step and each decision round is
one ``generate`` call; the expert rollouts behind the round's prompts run in lock step too (:func:`expert_plans`).
Metrics: :mod:`autodrive_p3.evaluation.closed_loop_metrics`; command: ``autodrive-p3 drive``; stage: ``python -m
stages.closed_loop``; docs/closed-loop.md.
"""

from __future__ import annotations

import dataclasses
import io
import math
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from autodrive_p3.config import ConfigError, Params, WorldSourceConfig
from autodrive_p3.data.images import save_frame
from autodrive_p3.data.navsim import CAMERAS, COMMAND_ONE_HOT, IMAGE_SIZE, stitch
from autodrive_p3.evaluation.baselines import constant_velocity
from autodrive_p3.evaluation.scoring import score_answer
from autodrive_p3.frames import global_to_local, navsim_to_answer
from autodrive_p3.metrics import navsim_sim
from autodrive_p3.rewards.functions import answer_to_navsim_poses
from autodrive_p3.types import HISTORY, HORIZON, STEP_S, Sample
from autodrive_p3.world.agents import PREDICT_S, Actor, Fleet, WorldState, curvature_speed, plan_accels, step_actor
from autodrive_p3.world.camera import navsim_rig
from autodrive_p3.world.ego import driving_command, relative_poses
from autodrive_p3.world.render import Obj, render
from autodrive_p3.world.scenario import EGO, Scene, generate_scene
from autodrive_p3.world.sim import AGENT_REPLAN_EVERY, DT, FAR_M, simulate, static_of

SOURCE = "navsim"  # 8 waypoints at 0.5 s: the horizon NAVSIM's tracker takes
DECISION_STEPS = int(round(STEP_S / DT))  # the policy answers every 0.5 s
WARMUP_STEPS = (HISTORY[SOURCE] - 1) * DECISION_STEPS  # 1.5 s: the clip's 4 frames exist at the first decision
PLAN_STEPS = HORIZON[SOURCE] * DECISION_STEPS  # 4 s of plan (40 tracker steps)
EGO_DIMS = EGO[SOURCE]


def check_seed(params: Params, where: str = "params.yaml") -> None:
    """Refuse a scenario seed shared with the training world (``common.seed``): held-out means another seed."""
    if params.closed_loop.seed == params.common.seed:
        raise ConfigError(
            f"{where}: closed_loop.seed: {params.closed_loop.seed} equals common.seed; the closed-loop scenarios "
            "must come from a seed no training split is drawn from"
        )


def scenario_knobs(params: Params) -> WorldSourceConfig:
    """The NAVSIM world's knobs with the episode's length (warm-up + control) and the closed loop's intention mix."""
    cfg = params.closed_loop
    keyframes = max(14, math.ceil((WARMUP_STEPS * DT + cfg.duration_s) / STEP_S - 1e-9))
    return dataclasses.replace(params.world.navsim, keyframes=keyframes, command_mix=dict(cfg.command_mix))


def make_scene(knobs: WorldSourceConfig, seed: int, index: int) -> Scene:
    return generate_scene(knobs, SOURCE, seed, index, f"closed_loop_{seed}_{index:04d}")


def episode_steps(params: Params) -> int:
    """10 Hz steps of an episode: the warm-up and ``closed_loop.duration_s`` of control (the scene may be longer:
    the world draws scenes of at least 7 s)."""
    return WARMUP_STEPS + int(round(params.closed_loop.duration_s / DT))


def expert_progress(params: Params, index: int) -> float:
    """Metres the world's own ego driver covers along the route in the control part of the episode (the goal)."""
    scene = make_scene(scenario_knobs(params), params.closed_loop.seed, index)
    log = simulate(scene, extra_s=episode_steps(params) * DT - scene.duration_s)
    return float(log.ego_s[-1] - log.ego_s[WARMUP_STEPS])


@dataclass
class Record:
    """What an episode leaves for the metrics (T = steps, N = actors, 0 = ego; global frame, 10 Hz)."""

    ego: np.ndarray  # float[T, 11] rear-axle states (navsim_sim StateIndex layout)
    poses: np.ndarray  # float[T, N, 3] box centre x, y, yaw (row 0: the ego's box centre)
    vels: np.ndarray  # float[T, N, 2]
    dims: np.ndarray  # float[N, 2] length, width
    cls: list[str]
    lights: dict[str, list[str]]  # light id -> state per step
    plans: list[tuple[int, np.ndarray]] = field(default_factory=list)  # (step, float[8, 3] global plan poses)
    decisions: int = 0
    fallbacks: int = 0
    failures: Counter = field(default_factory=Counter)  # why answers did not parse


class Episode:
    """One scene driven by one policy. ``render``: write the clip's frames (policies that read images, GIFs)."""

    def __init__(self, params: Params, index: int, frames_dir: Path | None, goal_m: float | None = None):
        self.params, self.index = params, index
        knobs = scenario_knobs(params)
        self.scene = make_scene(knobs, params.closed_loop.seed, index)
        self.goal_m = expert_progress(params, index) if goal_m is None else goal_m
        self.n_steps = episode_steps(params)
        actors = self.scene.actors
        self.vcurves = [curvature_speed(a.path) if a.behaviour == "drive" else None for a in actors]
        self.held = [0.0] * len(actors)
        self.fleet, self.agents = Fleet(actors), Fleet(actors[1:])
        self._world: tuple[int, WorldState] | None = None  # the decision step's world, for its step
        self.frames_dir = frames_dir
        self.static = static_of(self.scene) if frames_dir is not None else None
        self.rig = navsim_rig(params.world.navsim.width, params.world.navsim.height)
        self.frames: list[str] = []
        self.k = 0
        self.state: np.ndarray | None = None  # the ego's 11-state once the policy drives
        self.pending: np.ndarray | None = None  # tracked states still to execute, float[<=5, 11]
        self.s = float(self.scene.ego.s)  # the ego's arc length along its route (projection window)
        n = len(actors)
        self.rec = Record(
            np.zeros((self.n_steps, 11)), np.zeros((self.n_steps, n, 3)), np.zeros((self.n_steps, n, 2)),
            np.array([(a.length, a.width) for a in actors]), [a.cls for a in actors],
            {lid: [] for lid in self.scene.map.lights},
        )  # fmt: skip

    @property
    def done(self) -> bool:
        return self.k >= self.n_steps

    @property
    def wants_decision(self) -> bool:
        return not self.done and self.k >= WARMUP_STEPS and (self.k - WARMUP_STEPS) % DECISION_STEPS == 0

    # ---- the world ------------------------------------------------------------------------------------------------

    def _ego_row(self) -> tuple[np.ndarray, np.ndarray]:
        """(box centre pose, velocity) of the ego from its 11-state."""
        x, y, h, v = self.state[[navsim_sim.X, navsim_sim.Y, navsim_sim.H, navsim_sim.VX]]
        off = EGO_DIMS["centre_offset"]
        return np.array([x + off * math.cos(h), y + off * math.sin(h), h]), np.array(
            [v * math.cos(h), v * math.sin(h)]
        )

    def world(self) -> WorldState:
        """Every actor now; the ego where it really is, predicted at constant velocity (others cannot read plans)."""
        if self._world is not None and self._world[0] == self.k:  # asked by the sample, then by the step
            return self._world[1]
        actors = self.scene.actors
        if self.state is None:
            return self.fleet.state()
        w = self.agents.state()
        pose, vel = self._ego_row()
        fut = pose[None, :2] + vel[None] * np.array(PREDICT_S)[:, None]
        ego = actors[0]
        world = WorldState(
            np.vstack([pose, w.poses]), np.vstack([vel, w.vels]), np.vstack([[ego.length, ego.width], w.dims]),
            np.concatenate([fut[None], w.future]), np.r_[False, w.vru],
        )  # fmt: skip
        self._world = (self.k, world)
        return world

    def advance(self) -> None:
        """Run steps until the next decision (or the end): record, render key frames, move everyone."""
        while not self.done:
            if self.wants_decision and self.pending is None:
                return
            self._step()

    def _step(self) -> None:
        k, t, actors = self.k, self.k * DT, self.scene.actors
        lights = {lid: lt.state(t) for lid, lt in self.scene.map.lights.items()}
        world = self.world()
        ego = actors[0]
        if self.state is None:  # warm-up: the ego actor drives its route
            rear = ego.path.pose(ego.s)
            self.rec.ego[k, [0, 1, 2, 3, 5]] = [*rear, ego.v, ego.a]
        else:
            self.rec.ego[k] = self.state
        self.rec.poses[k], self.rec.vels[k] = world.poses, world.vels
        for lid, st in lights.items():
            self.rec.lights[lid].append(st)
        if k % DECISION_STEPS == 0 and self.frames_dir is not None:
            self._render(world)
        far = np.hypot(*(world.poses[:, :2] - world.poses[0, :2]).T) > FAR_M
        replan = k % AGENT_REPLAN_EVERY == 0
        moving = range(1 if self.state is not None else 0, len(actors))
        plan = [i for i in moving if actors[i].behaviour == "drive" and (i == 0 or replan)]
        if plan:  # every decision of the step at once (each reads the world, not the others' decisions)
            jobs = [(actors[i], i, world, lights, self.vcurves[i], bool(not far[i])) for i in plan]
            for i, acc in zip(plan, plan_accels(jobs), strict=True):
                self.held[i] = acc
        for i in moving:
            step_actor(actors[i], self.held[i], t, DT)
        if self.state is None and k + 1 == WARMUP_STEPS:
            self.state = self._handover()
        elif self.state is not None:
            self.state, self.pending = self.pending[0], self.pending[1:]
            if not len(self.pending):
                self.pending = None
        self.k += 1

    def _handover(self) -> np.ndarray:
        """The ego's 11-state when the policy takes over (from the warm-up's last two steps)."""
        ego = self.scene.ego
        x, y, h = ego.path.pose(ego.s)
        wz = navsim_sim.wrap(np.array(h - self.rec.ego[self.k, 2])) / DT
        steer = math.atan(EGO_DIMS["wheel_base"] * float(wz) / max(ego.v, 0.5))
        state = np.zeros(11)
        state[[0, 1, 2, 3, 5, 7, 9]] = [x, y, h, ego.v, ego.a, steer, float(wz)]
        return state

    def _render(self, world: WorldState) -> None:
        """The stitched 672x168 frame of this step, through the same JPEG round trips as the datasets' frames."""
        rear = self.rec.ego[self.k, :3]
        agents = self.scene.actors[1:]
        objs = [
            Obj(a.cls, *p.tolist(), a.length, a.width, a.height, key=f"{self.scene.name}/{a.id}")
            for p, a in zip(world.poses[1:], agents, strict=True)
        ]
        for lid, lt in self.scene.map.lights.items():
            objs.append(Obj("traffic_light", *lt.pose, 0.4, 0.4, 4.5, light_state=self.rec.lights[lid][self.k]))
        images = {}
        for ch in CAMERAS:
            buf = io.BytesIO()
            render(self.rig[ch], rear, self.static, objs, self.params.world.supersample).save(
                buf, format="JPEG", quality=self.params.world.jpeg_quality
            )
            images[ch] = Image.open(buf).convert("RGB")
        frame = stitch(images)
        path = self.frames_dir / f"e{self.index:04d}_{self.k:04d}.jpg"
        save_frame(frame, path, self.params.build_data.jpeg_quality)
        self.frames.append(path.as_posix())

    @property
    def images(self) -> list[Image.Image]:
        """The stitched frames as written (for GIFs): decoded from their JPEGs when asked, only GIFs look at them."""
        return [Image.open(f).convert("RGB") for f in self.frames]

    # ---- the policy's view ----------------------------------------------------------------------------------------

    def _expert_start(self, world: WorldState) -> tuple[Actor, list[WorldState]]:
        """The expert rollout's driver (the world's ego driver on the route from the ego's projection on it, at
        the ego's speed) and the worlds it plans against: the others' motion predicted every 0.5 s."""
        ego, route = self.scene.ego, self.scene.ego.path
        s, _ = route.project(self.state[None, :2], window=(self.s - 10.0, self.s + 40.0))
        self.s = float(s[0])
        ref = Actor("ref", ego.cls, ego.length, ego.width, ego.height, route, self.s, float(self.state[navsim_sim.VX]),
                    float(self.scene.extras["speed_limit"]), stop_lines=list(ego.stop_lines),
                    centre_offset=ego.centre_offset)  # fmt: skip
        ahead = []
        for b in range(len(PREDICT_S)):
            fut = world.future[:, np.minimum(np.arange(len(PREDICT_S)) + b, len(PREDICT_S) - 1)]
            poses = np.c_[world.future[:, b], world.poses[:, 2]]
            ahead.append(WorldState(poses, world.vels, world.dims, fut, world.vru))
        return ref, ahead

    def sample(self, policy: str, expert: np.ndarray) -> Sample:
        """The evaluation sample of this moment (``data.navsim._frame_sample``'s fields, from the simulation);
        ``expert``: this moment's plan of :func:`expert_plans`."""
        k = self.k
        plan = navsim_to_answer(expert)
        past = [k - DECISION_STEPS * j for j in range(HISTORY[SOURCE] - 1, 0, -1)]  # step k is not recorded yet
        origin = tuple(self.state[:3])
        poses = np.vstack([self.rec.ego[past, :3], self.state[:3]])
        history = navsim_to_answer(global_to_local(poses, origin))[:, :2]
        one_hot = driving_command(self.scene.ego.path, self.s, self.state[:3])
        command = COMMAND_ONE_HOT[int(np.argmax(one_hot))]
        if np.hypot(*plan[5, :2]) < self.params.build_data.command.stop_distance_m:
            command = "stop"
        v, a, wz = (float(self.state[i]) for i in (navsim_sim.VX, navsim_sim.AX, navsim_sim.YAW_RATE))
        frames = tuple(self.frames[-HISTORY[SOURCE] :]) if self.frames else (f"{self.scene.name}/not-rendered.jpg",)
        return Sample(
            sample_id=f"{policy}/{self.index:04d}/{k:04d}", source=SOURCE, split="test", scene=self.scene.name,
            frames=frames, image_size=IMAGE_SIZE, speed=abs(v), history=[tuple(p) for p in history],
            command=command, future=[tuple(p) for p in plan[:, :2].round(4)], ego_status=(v, 0.0, a, v * wz),
            future_heading=tuple(float(h) for h in plan[:, 2]), metric_ref=f"{self.scene.name}/{k}",
        )  # fmt: skip

    def act(self, sample: Sample, text: str) -> None:
        """Parse ``text`` (evaluation's rules and fallback), track the plan, queue its first 0.5 s."""
        scored = score_answer(sample, text)
        rel = answer_to_navsim_poses(scored["planning"])
        if navsim_sim.pose_problem(rel):  # parsed, but no plan a tracker can follow: the fallback too
            scored["fallback"], scored["failure"] = True, f"untrackable plan: {navsim_sim.pose_problem(rel)}"
            rel = answer_to_navsim_poses(constant_velocity(sample))
        self.rec.decisions += 1
        if scored["fallback"]:
            self.rec.fallbacks += 1
            self.rec.failures[scored["failure"]] += 1
        tracked = navsim_sim.simulate_poses(self.state, rel[None])[0]
        self.pending = tracked[1 : DECISION_STEPS + 1]
        self.rec.plans.append((self.k, navsim_sim.relative_to_global(self.state[:3], rel)))


def expert_plans(episodes: list[Episode]) -> list[np.ndarray]:
    """float[8, 3] each episode's expert plan from now (x fwd, y left, heading; relative to the ego): the world's ego
    driver's 4 s rollout along the route against the others' motion predicted at 0.5 s
    (``WorldState.future``) and the lights' known cycles.

    The episodes' rollouts run in lock step, each step's decisions in one :func:`plan_accels` call (the same floats
    as one :func:`plan_accel` per episode and step).
    """
    starts = [ep._expert_start(ep.world()) for ep in episodes]
    outs: list[list[np.ndarray]] = [[] for _ in episodes]
    for step in range(PLAN_STEPS):
        jobs = []
        for ep, (ref, ahead) in zip(episodes, starts, strict=True):
            t = ep.k * DT + step * DT
            w = ahead[min(int(step * DT / STEP_S), len(ahead) - 1)]
            lights = {lid: lt.state(t) for lid, lt in ep.scene.map.lights.items()}
            jobs.append((ref, 0, w, lights, ep.vcurves[0], True))
        for ep, (ref, _), out, acc in zip(episodes, starts, outs, plan_accels(jobs), strict=True):
            step_actor(ref, acc, ep.k * DT + step * DT, DT)
            if (step + 1) % DECISION_STEPS == 0:
                out.append(ep.scene.ego.path.pose(ref.s))
    return [relative_poses(ep.state[:3], np.array(out)) for ep, out in zip(episodes, outs, strict=True)]


@dataclass
class Drive:
    """One policy's episodes after the run, and where the wall time went."""

    policy: str
    episodes: list[Episode]
    sim_s: float  # wall seconds in the simulation (world, tracker, rendering)
    policy_s: float  # wall seconds in the policy's generate calls


def drive(policy, name: str, params: Params, mode: str, history: bool = True, frames_dir: Path | None = None,
          render_episodes: int = 0, goals: list[float] | None = None, progress=None,
          indices: list[int] | None = None) -> Drive:  # fmt: skip
    """Run ``params.closed_loop.episodes`` episodes with ``policy`` (``generate(samples, mode) -> [Generation]``).

    ``indices``: the scene indices to drive instead of ``0..episodes-1`` (tests pick scenes by their cause).
    Frames are rendered (into ``frames_dir``) for every episode when the policy reads images (``perceives``: a
    model folder), else for the first ``render_episodes`` (GIFs). ``history=False`` leaves the prompt's history out
    (the no_history variant). ``goals``: each episode's expert progress when already known (m).
    """
    reads_images = policy.perceives and name != "expert"
    episodes = []
    for j, i in enumerate(indices if indices is not None else range(params.closed_loop.episodes)):
        rendered = frames_dir is not None and (reads_images or j < render_episodes)
        goal = goals[j] if goals is not None else None
        episodes.append(Episode(params, i, frames_dir / name.replace("/", "_") if rendered else None, goal))
    sim_s = policy_s = 0.0
    while True:
        t0 = time.perf_counter()
        for ep in episodes:
            ep.advance()
        live = [ep for ep in episodes if ep.wants_decision]
        samples = [ep.sample(name, plan) for ep, plan in zip(live, expert_plans(live), strict=True)]
        if not history:
            samples = [s.without_history() for s in samples]
        sim_s += time.perf_counter() - t0
        if not live:
            break
        t0 = time.perf_counter()
        generations = policy.generate(samples, mode)
        policy_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        for ep, s, g in zip(live, samples, generations, strict=True):
            ep.act(s, g.text)
        sim_s += time.perf_counter() - t0
        if progress:
            progress(len(live))
    return Drive(name, episodes, sim_s, policy_s)
