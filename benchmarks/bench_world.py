"""Benchmark the synthetic world: frames rendered per second and the default world's build time.

    python benchmarks/bench_world.py            # default params.yaml world
    python benchmarks/bench_world.py --frames 200 --scenes 20
    python benchmarks/bench_world.py --mix 80   # + command / key-object proxies over 80 scenes per source
    python benchmarks/bench_world.py --human 40 # + PDMS (v1) of the logged human in every metric case of 40 logs

Prints: render throughput per camera kind (nuScenes CAM_FRONT, NAVSIM 3-camera frame), simulation time per
scene, the default world's build time (both datasets, written to a temporary folder), and the paper-scale
estimate extrapolated from the per-scene figures (850 scenes x 40 key frames, 1382 logs x 97 frames).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from autodrive_p3.config import load_params  # noqa: E402
from autodrive_p3.world.build import PAPER_SIZES, build_world  # noqa: E402
from autodrive_p3.world.camera import navsim_rig, nuscenes_front  # noqa: E402
from autodrive_p3.world.render import render  # noqa: E402
from autodrive_p3.world.scenario import generate_scene  # noqa: E402
from autodrive_p3.world.sim import objects_at, simulate, static_of  # noqa: E402
from autodrive_p3.world.stats import scene_stats, summarise  # noqa: E402


def bench_source(cfg, source: str, n_scenes: int, n_frames: int) -> dict[str, float]:
    src = getattr(cfg, source)
    cams = (
        [nuscenes_front(src.width, src.height)]
        if source == "nuscenes"
        else list(navsim_rig(src.width, src.height).values())
    )
    t_sim, scenes = 0.0, []
    for i in range(n_scenes):
        t0 = time.perf_counter()
        scene = generate_scene(src, source, 0, i, f"bench-{i}")
        log = simulate(scene)
        t_sim += time.perf_counter() - t0
        scenes.append((scene, log, static_of(scene)))
    done, t0 = 0, time.perf_counter()
    while done < n_frames:
        scene, log, static = scenes[done % len(scenes)]
        k = int(log.keyframes[done % len(log.keyframes)])
        for cam in cams:
            render(cam, log.ego_rear[k], static, objects_at(scene, log, k), cfg.supersample)
        done += 1
    t_render = time.perf_counter() - t0
    return {"sim_s_per_scene": t_sim / n_scenes, "frames_per_s": n_frames / t_render, "cams": len(cams),
            "keyframes": src.keyframes}  # fmt: skip


def mix(cfg, source: str, n: int) -> dict[str, float]:
    """Frame command shares and key objects per frame (world/stats.py proxies) over ``n`` scenes of ``source``."""
    src = getattr(cfg, source)
    cams = (
        [nuscenes_front(src.width, src.height)]
        if source == "nuscenes"
        else list(navsim_rig(src.width, src.height).values())
    )
    stats = [scene_stats(simulate(generate_scene(src, source, 0, i, f"mix-{i}")), cams, source) for i in range(n)]
    return summarise(source, stats)


def human(cfg, n: int) -> None:
    """PDMS (v1) of the logged human trajectory in every metric case of ``n`` NAVSIM logs: a realism check of the
    world's ego (navsim reports ~0.95 for real human drivers; a low DAC or NC here means the world's ego drives
    where a tracked car cannot, or into other agents)."""
    from autodrive_p3.metrics import pdms
    from autodrive_p3.world.navsim_writer import log_name_of, write_log

    src = cfg.navsim
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(n):
            scene = generate_scene(src, "navsim", 0, i, log_name_of(i))
            _, cases = write_log(Path(tmp), scene, simulate(scene), i, "trainval", 0, 32, 18, 1, 50)
            for case in cases:
                row = pdms.score(case, case["human_trajectory"], "v1")
                rows.append({**row, "log": i, "intention": scene.intention})
    keys = ("nc", "dac", "ddc", "ep", "ttc", "comfort", "score")
    print(f"logged human over {len(rows)} metric cases of {n} NAVSIM logs (v1):",
          {k: round(float(np.mean([r[k] for r in rows])), 3) for k in keys})  # fmt: skip
    for k in ("nc", "dac", "ttc", "comfort"):
        bad = [r for r in rows if r[k] < 1.0]
        by = sorted({r["intention"] for r in bad})
        print(f"  {k} < 1: {len(bad)} cases in {len({r['log'] for r in bad})} logs (intentions: {', '.join(by)})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--mix", type=int, default=0, help="scenes per source for the mix proxies (0: skip)")
    ap.add_argument("--human", type=int, default=0, help="NAVSIM logs whose logged human is scored (0: skip)")
    args = ap.parse_args()
    cfg = load_params(ROOT / "params.yaml").world
    if args.human:
        human(cfg, args.human)
        return
    if args.mix:
        for source in ("nuscenes", "navsim"):
            print(
                f"mix over {args.mix} {source} scenes:",
                {k: round(v, 3) for k, v in mix(cfg, source, args.mix).items()},
            )
    res = {}
    for source in ("nuscenes", "navsim"):
        r = bench_source(cfg, source, args.scenes, args.frames)
        res[source] = r
        src = getattr(cfg, source)
        images = r["frames_per_s"] * r["cams"]
        print(f"{source:9s} {src.width}x{src.height} x {r['cams']} cam(s): {r['frames_per_s']:.1f} frames/s "
              f"({images:.1f} images/s), simulation {r['sim_s_per_scene']:.2f} s/scene")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        m = build_world(cfg, 0, Path(tmp))
        total = time.perf_counter() - t0
    print(f"default world build: {total:.1f} s (nuScenes {m['nuscenes_build_s']:.1f} s for {m['nuscenes_frames']:.0f} "
          f"frames, NAVSIM {m['navsim_build_s']:.1f} s for {m['navsim_frames']:.0f} frames, "
          f"{m['navsim_metric_cases']:.0f} metric cases)")  # fmt: skip
    for source in ("nuscenes", "navsim"):
        r, size = res[source], PAPER_SIZES[source]
        scale = size["keyframes"] / getattr(cfg, source).keyframes
        est = size["scenes"] * (r["sim_s_per_scene"] * scale + size["keyframes"] / r["frames_per_s"])
        print(f"paper-scale {source} estimate (one process, no writing): {est / 60:.0f} min")


if __name__ == "__main__":
    main()
