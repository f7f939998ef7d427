"""Digest of every output a byte-identical speed-up of the world or the closed loop must keep: compare two checkouts.

For 4 closed-loop episodes x 11.5 s of params.yaml (constant velocity rendered, the expert): each episode's ego
states, poses, velocities, lights, plans, decisions, fallbacks, metrics, every sample given to the policy, the frame
JPEGs, the decoded images and the GIF; and every file of the unit tests' tiny world (``build_world``). Prints one
JSON object of 16-hex-digit sha256 prefixes; two checkouts agree when their outputs are equal.

The frames are written to ``--out`` (its name enters the samples' frame paths: use the same one for both runs).

Run (from a checkout, one after the other)::

    PYTHONPATH=src python benchmarks/digest_closed_loop.py --out /tmp/cl_digest > a.json
    (cd ../other && PYTHONPATH=src python benchmarks/digest_closed_loop.py --out /tmp/cl_digest > b.json)
    diff a.json b.json
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import shutil
import sys
from pathlib import Path

from autodrive_p3.config import load_params
from autodrive_p3.evaluation.baselines import BaselinePolicy
from autodrive_p3.evaluation.closed_loop import drive, expert_progress
from autodrive_p3.evaluation.closed_loop_metrics import episode_metrics
from autodrive_p3.evaluation.closed_loop_run import write_gif
from autodrive_p3.world.build import build_world

ROOT = Path(__file__).resolve().parents[1]


def h(*parts) -> str:
    m = hashlib.sha256()
    for p in parts:
        m.update(p if isinstance(p, bytes) else json.dumps(p, sort_keys=True, default=str).encode())
    return m.hexdigest()[:16]


class Spy:
    """The policy, recording every sample it is given."""

    def __init__(self, inner):
        self.inner, self.perceives, self.samples = inner, inner.perceives, []

    def generate(self, samples, mode, progress=None):
        self.samples += [dataclasses.asdict(s) for s in samples]
        return self.inner.generate(samples, mode)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="scratch folder (emptied)")
    args = ap.parse_args()
    shutil.rmtree(args.out, ignore_errors=True)
    p = load_params(ROOT / "params.yaml")
    p = dataclasses.replace(p, closed_loop=dataclasses.replace(p.closed_loop, episodes=4, duration_s=10.0))
    goals = [expert_progress(p, i) for i in range(4)]
    out = {"goals": h(goals)}
    for name, base, render in (("cv", "constant_velocity", 4), ("expert", "gt", 0)):
        spy = Spy(BaselinePolicy(base))
        d = drive(spy, name, p, "fast", frames_dir=args.out / "frames", render_episodes=render, goals=goals)
        out[f"{name}/samples"] = h(spy.samples)
        for ep in d.episodes:
            r = ep.rec
            out[f"{name}/{ep.index}/rec"] = h(r.ego.tobytes(), r.poses.tobytes(), r.vels.tobytes(), r.lights,
                                              [(k, pl.tobytes()) for k, pl in r.plans], r.decisions, r.fallbacks,
                                              dict(r.failures))  # fmt: skip
            out[f"{name}/{ep.index}/metrics"] = h(episode_metrics(ep, p.closed_loop.penalties))
            if ep.frames:
                out[f"{name}/{ep.index}/frames"] = h(*[Path(f).read_bytes() for f in ep.frames])
                out[f"{name}/{ep.index}/images"] = h(*[im.tobytes() for im in ep.images])
                write_gif(ep, args.out / "g.gif")
                out[f"{name}/{ep.index}/gif"] = h((args.out / "g.gif").read_bytes())
    sys.path.insert(0, str(ROOT / "tests" / "unit" / "world"))
    from conftest import tiny_world_config

    build_world(tiny_world_config(ROOT), 0, args.out / "world")
    files = sorted(q for q in (args.out / "world").rglob("*") if q.is_file())
    out["world"] = h(*[(str(q.relative_to(args.out / "world")), hashlib.sha256(q.read_bytes()).hexdigest())
                       for q in files])  # fmt: skip
    out["world_files"] = len(files)
    print(json.dumps(out, indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
