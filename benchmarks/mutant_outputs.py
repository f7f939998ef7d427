"""Is a surviving mutant of the PDM scorer equivalent? Score a fixed set of cases under the original and under each
named mutant (mutmut's trampolines in mutants/src, selected by MUTANT_UNDER_TEST) and compare the outputs bit for bit.

    .venv/bin/python benchmarks/mutant_outputs.py NAME...     # mutants/ must exist (make mutate)

Prints, per mutant, whether the PDM scores (v1 and v2, every case and trajectory) and the geometry details
(per-version observations, centreline, past, simulated reference and human, map flags, the ego-area flags of one
trajectory; values and dtypes) equal the original's, and the mutant's last error line if it raised. "same" is
evidence, not proof: the cases are hand-built scenes of tests/unit/metrics/pdms_scenes.py (ten random ones, objects
near the ego at t0, a red light, integer coordinates, a turned ego, an empty map, objects seen after step 40, a curved
centreline). One process per mutant, one core (docs/mutation.md).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _ints(v):
    """Every float that is a whole number -> int (a JSON case written with integer coordinates)."""
    if isinstance(v, float) and v.is_integer():
        return int(v)
    if isinstance(v, list):
        return [_ints(x) for x in v]
    if isinstance(v, dict):
        return {k: _ints(x) for k, x in v.items()}
    return v


def _cases() -> list[tuple[dict, list]]:
    from tests.unit.metrics.pdms_scenes import Y0, base_case, obj, random_case, straight

    cases = []
    for seed in range(10):
        c, t = random_case(seed)
        cases.append((c, [t.tolist(), straight(c["ego"]["vx"]), straight(8.0, dy=3.0)]))
    objs = [
        obj("near", 0.0, Y0 + 2.5),
        obj("touch", 6.4, Y0),
        obj("late", 30.0, Y0, steps=range(5, 51)),
        obj("ped", 20.0, 0.5, vx=-1.0, kind="PEDESTRIAN"),
        obj("cone", 40.0, Y0, kind="TRAFFIC_CONE"),
    ]
    red = [{"lane_connector_id": "C0", "steps": list(range(41))}]
    cases.append((base_case(objects=objs, red_lights=red), [straight(10.0), straight(20.0), straight(5.0, dy=4.0)]))
    integer = _ints(base_case(v=10.0, objects=[obj("a", 30, Y0, vx=2)]))
    cases.append((integer, [straight(10.0), straight(12.0, dy=2.0)]))
    turned = base_case(objects=[obj("a", 10.0, 5.0, heading=0.8)])
    turned["ego"].update(heading=0.3)
    cases.append((turned, [straight(10.0), straight(10.0, dy=-3.0)]))
    cases.append((base_case(map=[], route_lane_ids=[]), [straight(10.0)]))
    cases.append((base_case(objects=[obj("late", 30.0, Y0, steps=[45, 50])]), [straight(10.0), straight(15.0)]))
    curve = base_case(centerline=[[x, Y0 + 0.01 * x * x / 50, 0.02 * x / 50] for x in range(-60, 251, 2)])
    cases.append((curve, [straight(10.0), straight(10.0, dy=2.0)]))
    return cases


def dump() -> None:
    """Print the scores (line 1) and the geometry details (line 2) of every case, floats by repr."""
    import numpy as np

    from autodrive_p3.metrics import navsim_geometry as ng
    from autodrive_p3.metrics import pdms

    scores, details = [], []
    for case, trajs in _cases():
        scores += [pdms.score(case, t, v) for v in ("v1", "v2") for t in trajs]
        g = pdms.geometry(case)
        for v in ("v1", "v2"):
            o = g.observation(v)
            arrays = (o.step, o.track, o.bounds, o.centre, o.is_agent, o.stopped)
            details.append([o.tokens, [a.tolist() for a in arrays], [str(a.dtype) for a in arrays]])
        details.append([np.asarray(g.centerline.coords).tolist(), g.past.tolist(), g.ref_states.tolist()])
        details.append(
            [g.human_states.tolist(), [p.wkt for p, _ in g.red_lights], [sorted(s) for _, s in g.red_lights]]
        )
        flags = (g.drivable, g.lane, g.route_lane, g.intersection)
        details.append([[f.tolist() for f in flags], [str(f.dtype) for f in flags]])
        states = pdms.simulated_states(case, np.asarray(trajs[0]))[None]
        a = ng.ego_areas(g, states, ng.ego_coords(states))
        names = ("multiple_lanes", "non_drivable", "oncoming", "centre_in_intersection", "rear_axle_in_intersection")
        details.append([[getattr(a, k).tolist() for k in names], [str(getattr(a, k).dtype) for k in names]])
    print(json.dumps(scores, default=repr))
    print(json.dumps(details, default=repr))


def _run(mutant: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, MUTANT_UNDER_TEST=mutant, PYTHONPATH=f"{ROOT / 'mutants' / 'src'}{os.pathsep}{ROOT}")
    env.update(OMP_NUM_THREADS="1", PYTHONWARNINGS="ignore")
    return subprocess.run([sys.executable, __file__, "--dump"], env=env, capture_output=True, text=True, cwd=ROOT)


def main(names: list[str]) -> int:
    original = _run("none")  # no mutant: every trampoline calls the original function
    if original.returncode:
        print(original.stderr, file=sys.stderr)
        return 1
    want = original.stdout.splitlines()
    for name in names:
        got = _run(name)
        lines = got.stdout.splitlines() + ["", ""]
        same = ["same" if a == b else "DIFF" for a, b in zip(lines[:2], want, strict=True)]
        error = got.stderr.strip().splitlines()[-1][:100] if got.returncode else ""
        print(f"{name.rsplit('.', 1)[-1]}: scores {same[0]}, details {same[1]} {error}".rstrip())
    return 0


if __name__ == "__main__":
    if sys.argv[1:] == ["--dump"]:
        dump()
        sys.exit(0)
    sys.exit(main(sys.argv[1:]))
