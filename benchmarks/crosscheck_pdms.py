"""Cross-check of our NAVSIM scorer (metrics.pdms) against the REAL navsim scorer, where navsim is importable.

navsim (autonomousvision/navsim, branch v1.1 or main) and nuplan-devkit are not on the package registry and are
not dependencies of this project: this script only imports them (optional import) and exits with a message when
they are missing. Which scorer it checks follows the navsim on the path: v1.1 -> v1 PDMS; main (v2.x) -> v2 EPDMS
without and with the human penalty filter. Run it once per navsim checkout.

Each ``p3-metric-case/1`` case becomes the reference's inputs (EgoState, PDMDrivableMap, PDMPath, a PDMObservation
of DetectionsTracks at 0.1 s with red-light polygons on on-route connectors, the MetricCache with the PDM reference
and the human trajectory as 8 poses at 0.5 s, as the schema defines them), and each trajectory is scored by
``navsim.evaluate.pdm_score.pdm_score`` (v2: with ``LogReplayTrafficAgents``; score recomputed without EC as the
one-stage script does) and by ``pdms.score``. Trajectories per case: the human, the PDM reference, speed scalings,
lateral offsets, off-road swerves, straight lines at objects (collisions) and random perturbations.

    PYTHONPATH=src:.:<navsim>:<nuplan-devkit> python benchmarks/crosscheck_pdms.py \
        [--cases data/world/navsim/metric_cases/test.jsonl ...] [--scenes] [--limit N]

Prints, per mode, the fraction of trajectories whose sub-score equals navsim's (|d| <= 1e-6) and the max |d|, and
(v2) the max difference of the simulated ego states. Measured figures: docs/pdms.md.

Regression fixtures (tests/fixtures/reference/README.md): ``--write-fixtures DIR`` scores the fixture cases
(``fixture_cases``: a dozen hand-built and random scenes, stored whole) and trajectories with navsim and writes
``DIR/pdms_navsim-<v1.1|main>.json`` (main: also the v2 dataset runs of ``fixture_log``, aggregated by navsim's
one-stage script functions: ``reference_dataset``); ``tests/unit/metrics/test_reference_fixtures.py`` then requires
our scorer to equal it to 1e-9 (``make reference-fixtures`` runs both checkouts). Without navsim,
``--write-fixtures DIR --self-regression`` freezes OUR scorer's outputs instead (``DIR/pdms_self.json``, labelled
``cross_checked: false``):

    PYTHONPATH=src:.:<navsim>:<nuplan-devkit> python benchmarks/crosscheck_pdms.py \
        --write-fixtures tests/fixtures/reference
    .venv/bin/python benchmarks/crosscheck_pdms.py --write-fixtures tests/fixtures/reference --self-regression
"""

from __future__ import annotations

import argparse
import glob
import importlib
import json
import platform
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the test scenes
from autodrive_p3.metrics import pdms  # noqa: E402
from tests.fixtures.reference import PDMS_SCHEMA, write  # noqa: E402

T = 0.5 * np.arange(1, 9)
TOL = 1e-6


_REFERENCE_NAMES = {  # module -> the names the cross-check uses
    "nuplan.common.actor_state.agent": ("Agent",),
    "nuplan.common.actor_state.ego_state": ("EgoState",),
    "nuplan.common.actor_state.oriented_box": ("OrientedBox",),
    "nuplan.common.actor_state.scene_object": ("SceneObjectMetadata",),
    "nuplan.common.actor_state.state_representation": ("StateSE2", "StateVector2D", "TimePoint"),
    "nuplan.common.actor_state.static_object": ("StaticObject",),
    "nuplan.common.actor_state.tracked_objects": ("TrackedObjects",),
    "nuplan.common.actor_state.tracked_objects_types": ("AGENT_TYPES", "TrackedObjectType"),
    "nuplan.common.actor_state.vehicle_parameters": ("get_pacifica_parameters",),
    "nuplan.common.maps.maps_datatypes": ("SemanticMapLayer", "TrafficLightStatusType"),
    "nuplan.planning.simulation.observation.observation_type": ("DetectionsTracks",),
    "nuplan.planning.simulation.trajectory.interpolated_trajectory": ("InterpolatedTrajectory",),
    "nuplan.planning.simulation.trajectory.trajectory_sampling": ("TrajectorySampling",),
    "navsim.common.dataclasses": ("Trajectory",),
    "navsim.planning.metric_caching.metric_cache": ("MetricCache",),
    "navsim.planning.simulation.planner.pdm_planner.observation.pdm_observation": ("PDMObservation",),
    "navsim.planning.simulation.planner.pdm_planner.observation.pdm_occupancy_map": ("PDMDrivableMap",),
    "navsim.planning.simulation.planner.pdm_planner.scoring.pdm_scorer": ("PDMScorer", "PDMScorerConfig"),
    "navsim.planning.simulation.planner.pdm_planner.simulation.pdm_simulator": ("PDMSimulator",),
    "navsim.planning.simulation.planner.pdm_planner.utils.pdm_path": ("PDMPath",),
}


def _import_reference() -> tuple[dict | None, str]:
    """The navsim / nuplan names the cross-check uses, or None (with the reason) when they are not importable."""
    ns: dict = {}
    try:
        for module, names in _REFERENCE_NAMES.items():
            mod = importlib.import_module(module)
            ns.update({n: getattr(mod, n) for n in names})
        ns["ps"] = importlib.import_module("navsim.evaluate.pdm_score")
    except ImportError as e:
        return None, f"{type(e).__name__}: {e}"
    return ns, ""


class Reference:
    """The real navsim scorer on one ``p3-metric-case/1`` case (names from ``_import_reference``)."""

    def __init__(self, ns: dict, case: dict):
        self.ns, self.case = ns, case
        self.v2 = hasattr(ns["ps"], "pdm_score_from_interpolated_trajectory")
        self.sampling = ns["TrajectorySampling"](num_poses=40, interval_length=0.1)
        self.t0_us = int(round(float(case.get("timestamp", 1.62e9)) * 1e6))
        self.ego = self._ego(case["ego"], self.t0_us)
        from shapely.geometry import Polygon

        polys = [Polygon(m["polygon"]) for m in case["map"]]
        layer = ns["SemanticMapLayer"]
        layers = [layer[m["layer"]] for m in case["map"]]
        self.dmap = ns["PDMDrivableMap"]([m["id"] for m in case["map"]], layers, polys)
        self.centerline = ns["PDMPath"]([ns["StateSE2"](*p) for p in case["centerline"]])
        self.route = list(case["route_lane_ids"])
        self.pdm_traj = ns["ps"].transform_trajectory(self._traj(case["pdm_reference"]), self.ego)
        n_frames = 41 if self.v2 else 51
        self.frames = [
            ns["DetectionsTracks"](
                ns["TrackedObjects"](
                    [self._object(o, r) for o in case["objects"] for r in o["states"] if int(r[0]) == step]
                )
            )
            for step in range(n_frames)
        ]
        self.lanes = {
            m["id"]: _Lane(p)
            for m, p in zip(case["map"], polys, strict=True)
            if m["layer"] in ("LANE", "LANE_CONNECTOR") and m["id"] in self.route
        }
        red, green = ns["TrafficLightStatusType"].RED, ns["TrafficLightStatusType"].GREEN
        self.lights = [
            [_Light(r["lane_connector_id"], red if step in r["steps"] else green) for r in case["red_lights"]]
            for step in range(n_frames)
        ]
        past = [
            self._ego(dict(x=r[1], y=r[2], heading=r[3], vx=r[4], vy=r[5], ax=r[6], ay=r[7]), self.t0_us + _us(r[0]))
            for r in case["past_human"]
        ]
        self.past = ns["InterpolatedTrajectory"](past) if len(past) > 1 else None

    def _ego(self, rec: dict, t_us: int):
        ns = self.ns
        return ns["EgoState"].build_from_rear_axle(
            rear_axle_pose=ns["StateSE2"](rec["x"], rec["y"], rec["heading"]),
            rear_axle_velocity_2d=ns["StateVector2D"](rec["vx"], rec["vy"]),
            rear_axle_acceleration_2d=ns["StateVector2D"](rec["ax"], rec["ay"]),
            tire_steering_angle=rec.get("tire_angle", 0.0),
            time_point=ns["TimePoint"](t_us),
            vehicle_parameters=ns["get_pacifica_parameters"](),
            is_in_auto_mode=True,
            angular_vel=rec.get("yaw_rate", 0.0),
            angular_accel=rec.get("yaw_acc", 0.0),
            tire_steering_rate=rec.get("steering_rate", 0.0),
        )

    def _object(self, o: dict, row):
        ns = self.ns
        kind = ns["TrackedObjectType"][o["type"]]
        box = ns["OrientedBox"](ns["StateSE2"](row[1], row[2], row[3]), o["length"], o["width"], o["height"])
        meta = ns["SceneObjectMetadata"](
            timestamp_us=self.t0_us + int(row[0]) * 100_000,
            token=f"{o['track_token']}_{int(row[0])}",
            track_id=None,
            track_token=o["track_token"],
        )
        if kind in ns["AGENT_TYPES"]:
            return ns["Agent"](kind, box, ns["StateVector2D"](row[4], row[5]), meta)
        return ns["StaticObject"](kind, box, meta)

    def _traj(self, poses):
        return self.ns["Trajectory"](np.asarray(poses, dtype=np.float64))

    def _cache(self):
        ns = self.ns
        obs_cls = ns["PDMObservation"]
        if not self.v2:
            obs = obs_cls(self.sampling, self.sampling, 100.0, observation_sample_res=1)
            obs.update_detections_tracks(self.frames)
            return ns["MetricCache"](None, self.pdm_traj, self.ego, obs, self.centerline, self.route, self.dmap)
        from navsim.common.enums import SceneFrameType

        obs = obs_cls(self.sampling, self.sampling, 100.0, observation_sample_res=1, extend_observation_for_ttc=False)
        obs.update_detections_tracks(self.frames, self.lights, self.lanes, compute_traffic_light_data=True)
        return ns["MetricCache"](
            file_path=None,
            log_name=self.case.get("log_name", "log"),
            timepoint=self.ego.time_point,
            scene_type=SceneFrameType[self.case.get("scene_type", "ORIGINAL")],
            trajectory=self.pdm_traj,
            human_trajectory=self._traj(self.case["human_trajectory"]),
            past_human_trajectory=self.past,
            ego_state=self.ego,
            observation=obs,
            centerline=self.centerline,
            route_lane_ids=self.route,
            drivable_area_map=self.dmap,
            past_detections_tracks=[],
            current_tracked_objects=[self.frames[0]],
            future_tracked_objects=self.frames[1:],
            map_parameters=None,
        )

    def score(self, poses, human_penalty_filter: bool = False) -> tuple[dict, np.ndarray | None]:
        ns = self.ns
        sim = ns["PDMSimulator"](self.sampling)
        if not self.v2:
            scorer = ns["PDMScorer"](self.sampling)
            r = ns["ps"].pdm_score(self._cache(), self._traj(poses), self.sampling, sim, scorer)
            out = dict(
                nc=r.no_at_fault_collisions,
                dac=r.drivable_area_compliance,
                ddc=r.driving_direction_compliance,
                ep=r.ego_progress,
                ttc=r.time_to_collision_within_bound,
                comfort=r.comfort,
                score=r.score,
            )
            return {k: float(v) for k, v in out.items()}, None
        from navsim.planning.simulation.planner.pdm_planner.utils.pdm_enums import WeightedMetricIndex
        from navsim.traffic_agents_policies.log_replay_traffic_agents import LogReplayTrafficAgents

        scorer = ns["PDMScorer"](self.sampling, ns["PDMScorerConfig"](human_penalty_filter=human_penalty_filter))
        cache = self._cache()
        rows, states = ns["ps"].pdm_score(
            cache, self._traj(poses), self.sampling, sim, scorer, LogReplayTrafficAgents(self.sampling)
        )
        self.last_row = rows.assign(  # the columns navsim's one-stage script adds before its EC aggregation
            valid=True,
            log_name=cache.log_name,
            frame_type=cache.scene_type,
            start_time=cache.timepoint.time_s,
            ego_simulated_states=[states],
            token=self.case["token"],
        )
        r = rows.iloc[0]
        weights = np.asarray(r["weighted_metrics_array"], dtype=np.float64).copy()
        values = np.asarray(r["weighted_metrics"], dtype=np.float64).copy()
        weights[WeightedMetricIndex.TWO_FRAME_EXTENDED_COMFORT] = 0.0  # no EC for a single frame (one-stage script)
        values[WeightedMetricIndex.TWO_FRAME_EXTENDED_COMFORT] = 0.0
        out = dict(
            nc=r["no_at_fault_collisions"],
            dac=r["drivable_area_compliance"],
            ddc=r["driving_direction_compliance"],
            tlc=r["traffic_light_compliance"],
            ep=r["ego_progress"],
            ttc=r["time_to_collision_within_bound"],
            lk=r["lane_keeping"],
            hc=r["history_comfort"],
            score=float(r["multiplicative_metrics_prod"]) * float((values * weights).sum() / weights.sum()),
        )
        return {k: float(v) for k, v in out.items()}, np.asarray(states)


_V2_COLUMNS = {  # our key -> navsim's column
    "nc": "no_at_fault_collisions",
    "dac": "drivable_area_compliance",
    "ddc": "driving_direction_compliance",
    "tlc": "traffic_light_compliance",
    "ep": "ego_progress",
    "ttc": "time_to_collision_within_bound",
    "lk": "lane_keeping",
    "hc": "history_comfort",
    "ec": "two_frame_extended_comfort",
    "score": "score",
}


def reference_dataset(ns: dict, cases: list[dict], poses: dict, human_penalty_filter: bool) -> list[dict]:
    """navsim main's one-stage dataset scoring of one trajectory per case: ``pdm_score`` per frame, then the
    script's own ``infer_start_adjacent_mapping``, ``create_scene_aggregators`` (two-frame extended comfort over
    consecutive frames) and ``compute_final_scores``. Rows as ``pdms.score_dataset`` returns them (case order)."""
    import pandas as pd
    from navsim.planning.script import run_pdm_score_one_stage as one_stage

    frames = []
    for case in cases:
        ref = Reference(ns, case)
        ref.score(poses[case["token"]], human_penalty_filter)
        frames.append(ref.last_row)
    df = pd.concat(frames, ignore_index=True)
    mapping = one_stage.infer_start_adjacent_mapping(df)
    df = one_stage.create_scene_aggregators(mapping, df, ns["TrajectorySampling"](num_poses=40, interval_length=0.1))
    df = one_stage.compute_final_scores(df).set_index("token")
    return [{"token": c["token"], **{k: float(df.loc[c["token"], v]) for k, v in _V2_COLUMNS.items()}} for c in cases]


class _Lane:  # what the observation reads of an on-route lane connector
    def __init__(self, polygon):
        self.polygon = polygon


class _Light:  # what the observation reads of a TrafficLightStatusData
    def __init__(self, lane_connector_id: str, status):
        self.lane_connector_id, self.status = lane_connector_id, status


def _us(t_s: float) -> int:
    return int(round(t_s * 1e6))


def _headings(xy: np.ndarray) -> np.ndarray:
    d = np.diff(np.vstack([[0.0, 0.0], xy]), axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    for i in np.nonzero(np.hypot(d[:, 0], d[:, 1]) < 0.2)[0]:
        h[i] = h[i - 1] if i else 0.0
    return h


def trajectories(case: dict, rng: np.random.Generator, n_random: int = 4) -> dict[str, np.ndarray]:
    """Human, PDM reference, speed scalings, lateral offsets, swerves, aims at the nearest objects, random walks."""
    human = np.asarray(case["human_trajectory"], dtype=np.float64)
    out = {"human": human, "pdm": np.asarray(case["pdm_reference"], dtype=np.float64)}
    for f in (0.0, 0.5, 0.8, 1.2, 1.5):
        out[f"speed{f}"] = human * [f, f, 1.0]
    for dy, ramp in [(d, "lat") for d in (-6.0, -3.5, -1.0, 1.0, 3.5, 6.0)] + [(d, "swerve") for d in (-12.0, 12.0)]:
        p = human.copy()
        p[:, 1] += dy * (np.clip(T / 2.0, 0, 1) if ramp == "lat" else (T / 4.0) ** 2)
        p[:, 2] = _headings(p[:, :2])
        out[f"{ramp}{dy}"] = p
    e = case["ego"]
    c, s = np.cos(e["heading"]), np.sin(e["heading"])
    near = sorted(case["objects"], key=lambda o: np.hypot(o["states"][0][1] - e["x"], o["states"][0][2] - e["y"]))
    for o in near[:3]:
        for step in (20, 40):
            rows = [r for r in o["states"] if r[0] == step]
            if not rows:
                continue
            dx, dy = rows[0][1] - e["x"], rows[0][2] - e["y"]
            lx, ly = c * dx + s * dy, -s * dx + c * dy
            if lx >= 1 and np.hypot(lx, ly) <= 80:
                xy = np.outer(T / 4.0 / (step / 40.0), [lx, ly])  # reaches the object's position at `step`
                out[f"aim_{o['track_token'][:6]}_{step}"] = np.concatenate([xy, _headings(xy)[:, None]], axis=1)
    for i in range(n_random):
        p = human.copy()
        p[:, 0] *= rng.uniform(0.3, 1.6)
        p[:, 1] += np.cumsum(rng.normal(0, 0.6, 8))
        p[:, 2] = _headings(p[:, :2]) + rng.normal(0, 0.05, 8)
        out[f"rand{i}"] = p
    return out


def default_cases(paths: list[str], scenes: bool) -> list[dict]:
    cases = [json.loads(line) for p in paths for line in Path(p).read_text().splitlines() if line.strip()]
    if scenes or not cases:
        from tests.unit.metrics.pdms_scenes import random_case
        from tests.unit.metrics.test_pdms import HUMAN, SCENES

        cases += [dict(s[1], token=f"scene:{s[0]}") for s in SCENES + HUMAN]
        cases += [random_case(seed)[0] for seed in range(20)]
    return cases


# Fixture cases: the hand-built scenes (test_pdms.SCENES / HUMAN ids) that put a sub-metric at 0 or 0.5, and random
# cases with objects; trajectories kept per case (names of ``trajectories``; "aim" = the first aim at an object).
FIXTURE_SCENES = (
    "parked car ahead: stopped track, at fault",
    "traffic cone ahead: static object, NC 0.5",
    "side contact while straddling lanes: at fault",
    "oncoming lane at 3 m/s: 3.3 m per second",
    "oncoming side of an intersection: not in v2",
    "enters a red on-route lane connector",
    "closing on a slower car: TTC 0 within 5 s (v1)",
    "0.7 m off the centreline for 4 s",
    "human drove off-road too: DAC, DDC, LK flip to 1",
    "synthetic scene: no filter",
)
FIXTURE_SEEDS = (1, 3, 7)
FIXTURE_TRAJECTORIES = (
    "human", "pdm", "speed0.0", "speed0.5", "speed1.5", "lat-3.5", "lat1.0", "swerve-12.0", "swerve12.0", "aim",
    "rand0", "rand1",
)  # fmt: skip


def fixture_cases() -> list[dict]:
    """The cases of the regression fixtures (tokens ``scene:<id>`` and ``rand<seed>``)."""
    from tests.unit.metrics.pdms_scenes import random_case
    from tests.unit.metrics.test_pdms import HUMAN, SCENES

    by_name = {s[0]: s[1] for s in SCENES + HUMAN}
    return [dict(by_name[n], token=f"scene:{n}") for n in FIXTURE_SCENES] + [random_case(s)[0] for s in FIXTURE_SEEDS]


def fixture_trajectories(case: dict, seed: int = 0) -> dict[str, np.ndarray]:
    named = trajectories(case, np.random.default_rng(seed), n_random=2)
    aims = [k for k in named if k.startswith("aim_")]
    if aims:
        named["aim"] = named[aims[0]]
    return {k: named[k] for k in FIXTURE_TRAJECTORIES if k in named}


def fixture_log() -> list[dict]:
    """Three consecutive frames of one log (0.5 s apart) for v2 extended comfort, and a fourth in another log."""
    from tests.unit.metrics.pdms_scenes import base_case

    frames = [base_case(token=f"log:f{i}", x=5.0 * i, log_name="log", timestamp=100.0 + 0.5 * i) for i in range(3)]
    return frames + [base_case(token="other:g0", log_name="other", timestamp=100.5)]


FIXTURE_LOG_RUNS = {  # run name -> the trajectory of each frame (f0, f1, f2, g0), names of ``fixture_trajectories``
    "steady": ("human", "human", "human", "human"),
    "brakes then swerves": ("human", "speed0.5", "lat1.0", "speed0.0"),
}


def _commit(path: str = ".") -> str:
    try:
        out = subprocess.run(["git", "-C", path, "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return out.stdout.strip()


def write_fixtures(out_dir: Path, ns: dict | None) -> Path:
    """Score the fixture cases with navsim (``ns``) or, when ``ns`` is None, with our scorer; write the JSON."""
    import scipy
    import shapely

    cases = fixture_cases()
    rows = []
    modes = None
    for case in cases:
        ref = Reference(ns, case) if ns is not None else None
        if ref is not None:
            modes = (("v2", False), ("v2", True)) if ref.v2 else (("v1", False),)
        else:
            modes = (("v1", False), ("v2", False), ("v2", True))
        for name, poses in fixture_trajectories(case).items():
            expected = {}
            for version, hpf in modes:
                mode = f"{version}_hpf" if hpf else version
                if ref is not None:
                    expected[mode] = ref.score(poses, hpf)[0]
                else:
                    expected[mode] = pdms.score(case, poses, version, human_penalty_filter=hpf)
            rows.append({"token": case["token"], "trajectory": name, "poses": poses, "expected": expected})
    datasets = []
    if modes[0][0] != "v1" or ns is None:  # the v2 dataset aggregation, extended comfort over consecutive frames
        log = fixture_log()
        for run, names in FIXTURE_LOG_RUNS.items():
            poses = {c["token"]: fixture_trajectories(c)[n] for c, n in zip(log, names, strict=True)}
            for hpf in (False, True):
                if ns is None:
                    got = pdms.score_dataset(log, poses, "v2", human_penalty_filter=hpf)
                else:
                    got = reference_dataset(ns, log, poses, hpf)
                datasets.append({"run": run, "human_penalty_filter": hpf, "poses": poses, "expected": got})
        cases = cases + log
    if ns is None:
        name, source = (
            "pdms_self.json",
            {
                "scorer": "autodrive_p3.metrics.pdms (self-regression, not yet cross-checked against navsim)",
                "cross_checked": False,
            },
        )
    else:
        tag = "main" if modes[0][0] == "v2" else "v1.1"
        name, source = (
            f"pdms_navsim-{tag}.json",
            {
                "scorer": f"navsim {tag} navsim.evaluate.pdm_score.pdm_score",
                "cross_checked": True,
                "navsim_commit": _commit(str(Path(ns["ps"].__file__).parent)),
                "nuplan_devkit_commit": _commit(str(Path(importlib.import_module("nuplan").__file__).parent)),
            },
        )
    source |= {
        "commit": _commit(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "shapely": shapely.__version__,
        "scipy": scipy.__version__,
        "command": " ".join(["python", *sys.argv]),
    }
    path = out_dir / name
    write(path, {"schema": PDMS_SCHEMA, "source": source, "cases": cases, "scores": rows, "datasets": datasets})
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="*", default=sorted(glob.glob("data/world/navsim/metric_cases/*.jsonl")))
    ap.add_argument("--scenes", action="store_true", help="also the hand-built test scenes and random cases")
    ap.add_argument("--limit", type=int, default=None, help="first N cases only")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--write-fixtures", type=Path, default=None, metavar="DIR", help="write regression fixtures")
    ap.add_argument("--self-regression", action="store_true", help="with --write-fixtures: OUR scorer's outputs")
    args = ap.parse_args()
    ns, why = _import_reference()
    if args.write_fixtures is not None:
        if ns is None and not args.self_regression:
            sys.exit(f"crosscheck_pdms: navsim not importable ({why}); pass --self-regression to freeze ours instead")
        warnings.filterwarnings("ignore")
        path = write_fixtures(args.write_fixtures, None if args.self_regression else ns)
        print(f"crosscheck_pdms: wrote {path} ({path.stat().st_size} bytes)")
        return
    if ns is None:
        print(f"crosscheck_pdms: skipped, navsim / nuplan-devkit not importable ({why})")
        return
    warnings.filterwarnings("ignore")  # navsim's shapely / pandas warnings
    cases = default_cases(args.cases, args.scenes)[: args.limit]
    rng = np.random.default_rng(args.seed)
    stats: dict[str, dict[str, list]] = {}
    state_diff, n_traj, t0 = 0.0, 0, time.perf_counter()
    for case in cases:
        ref = Reference(ns, case)
        modes = (("v2", False), ("v2", True)) if ref.v2 else (("v1", False),)
        for poses in trajectories(case, rng).values():
            n_traj += 1
            for version, hpf in modes:
                theirs, states = ref.score(poses, hpf)
                ours = pdms.score(case, poses, version, human_penalty_filter=hpf)
                table = stats.setdefault(f"{version}{' + human filter' if hpf else ''}", {})
                for k, v in theirs.items():
                    table.setdefault(k, []).append(abs(ours[k] - v))
                if states is not None and not hpf:
                    d = np.abs(pdms.simulated_states(case, poses) - states)
                    state_diff = max(state_diff, float(d[:, :2].max()))
    print(f"{len(cases)} cases, {n_traj} trajectories, {time.perf_counter() - t0:.0f} s")
    for mode, table in stats.items():
        print(f"\n{mode}\n{'metric':8s} {'n':>6s} {'exact':>8s} {'max |d|':>10s}")
        for k, diffs in table.items():
            d = np.asarray(diffs)
            print(f"{k:8s} {len(d):6d} {np.mean(d <= TOL):8.4f} {d.max():10.3g}")
    if stats.get("v2"):
        print(f"\nsimulated ego states: max |d| of x, y = {state_diff:.3g} m")


if __name__ == "__main__":
    main()
