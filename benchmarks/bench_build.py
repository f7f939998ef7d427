"""Benchmark of the P3 data build: samples per second, and the estimate for all 34,149 nuScenes key frames.

Two inputs:
* ``--world DIR`` (default ``data/world`` when it exists): the world stage's output, built exactly as the
  ``build_data`` stage does (both sources, params.yaml's ``build_data`` section);
* a generated **nuScenes-sized** dataroot (always): ``--scenes`` scenes of ``--keyframes`` key frames (real
  nuScenes: 850 scenes x ~40), 1600x900 CAM_FRONT JPEGs (the real size), ``--objects`` annotated objects per scene
  (real: ~35 per key frame), CAN pose files. Its time per key frame is extrapolated to 34,149 key frames.

Run: ``python benchmarks/bench_build.py [--scenes 4 --keyframes 40 --objects 40]`` (prints figures; nothing asserted).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

from autodrive_p3.config import load_params
from autodrive_p3.data.build import navsim_to_files, nuscenes_to_files, rules_from
from autodrive_p3.data.nuscenes import open_nuscenes
from autodrive_p3.frames import yaw_quaternion

NUSCENES_KEY_FRAMES = 34149  # v1.0-trainval + test key frames
CATEGORIES = ("vehicle.car", "vehicle.truck", "human.pedestrian.adult", "vehicle.bicycle", "movable_object.barrier")


def make_dataroot(root: Path, scenes: int, keyframes: int, objects: int, seed: int = 0) -> int:
    """A nuScenes-format dataroot of realistic size per key frame; returns the number of key frames."""
    rng = np.random.default_rng(seed)
    v = root / "v1.0-bench"
    v.mkdir(parents=True)
    (root / "maps").mkdir()
    Image.new("L", (20, 20), 255).save(root / "maps" / "map.png")
    (root / "samples" / "CAM_FRONT").mkdir(parents=True)
    (root / "can_bus").mkdir()
    base = (rng.random((900 // 4, 1600 // 4, 3)) * 255).astype(np.uint8)
    base = np.asarray(Image.fromarray(base).resize((1600, 900), Image.Resampling.BICUBIC))
    t = {k: [] for k in ("instance", "sample", "sample_data", "ego_pose", "sample_annotation", "scene")}
    t["category"] = [{"token": c, "name": c, "description": ""} for c in CATEGORIES]
    t["attribute"] = []
    t["visibility"] = [{"token": str(i), "level": f"v{i}", "description": ""} for i in range(1, 5)]
    t["sensor"] = [{"token": "L", "channel": "LIDAR_TOP", "modality": "lidar"},
                   {"token": "C", "channel": "CAM_FRONT", "modality": "camera"}]  # fmt: skip
    t["calibrated_sensor"] = [
        {"token": "cl", "sensor_token": "L", "translation": [0.94, 0, 1.84], "rotation": yaw_quaternion(-np.pi / 2),
         "camera_intrinsic": []},
        {"token": "cc", "sensor_token": "C", "translation": [1.7, 0, 1.5], "rotation": [0.5, -0.5, 0.5, -0.5],
         "camera_intrinsic": [[1266.0, 0, 816.0], [0, 1266.0, 491.0], [0, 0, 1]]},
    ]  # fmt: skip
    t["log"] = [{"token": "log", "logfile": "", "vehicle": "", "date_captured": "", "location": "boston-seaport"}]
    t["map"] = [{"token": "map", "log_tokens": ["log"], "category": "semantic_prior", "filename": "maps/map.png"}]
    for sc in range(scenes):
        name = f"scene-{sc + 1:04d}"
        speed, yaw_rate = rng.uniform(0, 12), rng.uniform(-0.1, 0.1)
        toks = [f"{sc}-{k}" for k in range(keyframes)]
        t["scene"].append({"token": name, "name": name, "description": "", "log_token": "log", "nbr_samples":
                           keyframes, "first_sample_token": toks[0], "last_sample_token": toks[-1]})  # fmt: skip
        ego = []
        for k, tok in enumerate(toks):
            yaw = yaw_rate * k * 0.5
            x = speed * k * 0.5 * np.cos(yaw)
            y = speed * k * 0.5 * np.sin(yaw)
            ego.append((x, y, yaw))
            ts = 1_500_000_000_000_000 + sc * 10**9 + k * 500_000
            link = {"prev": toks[k - 1] if k else "", "next": toks[k + 1] if k + 1 < keyframes else ""}
            t["sample"].append({"token": tok, "timestamp": ts, "scene_token": name, **link})
            t["ego_pose"].append({"token": tok, "translation": [x, y, 0], "rotation": yaw_quaternion(yaw),
                                  "timestamp": ts})  # fmt: skip
            fname = f"samples/CAM_FRONT/{tok}.jpg"
            Image.fromarray(np.roll(base, 7 * k, axis=1)).save(root / fname, quality=90)
            for ch, cs, fn, w, h in (("L", "cl", f"samples/LIDAR_TOP/{tok}.bin", 0, 0), ("C", "cc", fname, 1600, 900)):
                sd_link = {key: (f"{ch}{val}" if val else "") for key, val in link.items()}
                t["sample_data"].append({"token": f"{ch}{tok}", "sample_token": tok, "ego_pose_token": tok,
                                         "calibrated_sensor_token": cs, "filename": fn, "fileformat": "", "width": w,
                                         "height": h, "timestamp": ts, "is_key_frame": True, **sd_link})  # fmt: skip
        msgs = [{"utime": 1_500_000_000_000_000 + sc * 10**9 + i * 20_000, "vel": [speed, 0, 0]}
                for i in range(keyframes * 25)]  # fmt: skip
        (root / "can_bus" / f"{name}_pose.json").write_text(json.dumps(msgs))
        for o in range(objects):
            cat = CATEGORIES[o % len(CATEGORIES)]
            x0, y0 = rng.uniform(-10, 60), rng.uniform(-15, 15)
            vx, vy, oyaw = rng.uniform(-8, 8), rng.uniform(-1, 1), rng.uniform(-np.pi, np.pi)
            inst = f"{sc}-o{o}"
            anns = [f"{inst}-{k}" for k in range(keyframes)]
            t["instance"].append({"token": inst, "category_token": cat, "nbr_annotations": keyframes,
                                  "first_annotation_token": anns[0], "last_annotation_token": anns[-1]})  # fmt: skip
            for k, tok in enumerate(anns):
                t["sample_annotation"].append({
                    "token": tok, "sample_token": toks[k], "instance_token": inst, "attribute_tokens": [],
                    "visibility_token": str(1 + (o + k) % 4), "translation": [x0 + vx * k * 0.5, y0 + vy * k * 0.5, 1],
                    "size": [1.9, 4.5, 1.6], "rotation": yaw_quaternion(oyaw), "num_lidar_pts": 5, "num_radar_pts": 0,
                    "prev": anns[k - 1] if k else "", "next": anns[k + 1] if k + 1 < keyframes else ""})  # fmt: skip
    for name, records in t.items():
        (v / f"{name}.json").write_text(json.dumps(records))
    return scenes * keyframes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--world", type=Path, default=Path("data/world"))
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--keyframes", type=int, default=40)
    ap.add_argument("--objects", type=int, default=40)
    args = ap.parse_args()
    cfg = load_params().build_data
    rules = rules_from(cfg)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        import nuscenes.nuscenes  # noqa: F401  (the devkit import, ~1-2 s once per process, timed apart)

        print(f"devkit import: {time.perf_counter() - t0:.2f} s")
        if (args.world / "nuscenes" / cfg.nuscenes_version).is_dir():
            t0 = time.perf_counter()
            b = nuscenes_to_files(args.world / "nuscenes", cfg.nuscenes_version, cfg.nuscenes_splits,
                                  tmp / "n.parquet", tmp / "o.parquet", tmp / "nf", rules)  # fmt: skip
            dt = time.perf_counter() - t0
            kf = b.stats.get("nuscenes_key_frames", 0)
            print(f"default world, nuScenes (workers=1, incl. table load): {len(b.samples)} samples from {kf:.0f}"
                  f" key frames in {dt:.2f} s = {len(b.samples) / dt:.1f} samples/s")  # fmt: skip
        if (args.world / "navsim" / "navsim_logs").is_dir():
            t0 = time.perf_counter()
            b = navsim_to_files(args.world / "navsim", cfg.navsim_splits, tmp / "v.parquet", tmp / "vf", rules,
                                cfg.navsim_frame_interval, cfg.large_vehicle_length_m)  # fmt: skip
            dt = time.perf_counter() - t0
            print(
                f"default world, NAVSIM: {len(b.samples)} samples in {dt:.2f} s = {len(b.samples) / dt:.1f} samples/s"
            )
        root = tmp / "paper"
        t0 = time.perf_counter()
        n_kf = make_dataroot(root, args.scenes, args.keyframes, args.objects)
        print(f"generated nuScenes-sized dataroot: {n_kf} key frames (1600x900) in {time.perf_counter() - t0:.1f} s")
        t0 = time.perf_counter()
        open_nuscenes(root, "v1.0-bench")  # the table load alone (the build below does it again)
        load_s = time.perf_counter() - t0
        for workers in (1, 2):
            c0 = time.process_time()
            t0 = time.perf_counter()
            b = nuscenes_to_files(root, "v1.0-bench", {"train": "all"}, tmp / "p.parquet", tmp / "po.parquet",
                                  tmp / "pf", rules, workers=workers)  # fmt: skip
            dt = time.perf_counter() - t0 - load_s  # the build loads the tables again; imports are cached
            est = dt / n_kf * NUSCENES_KEY_FRAMES / 60
            cpu = time.process_time() - c0  # this process only: meaningful for workers=1
            if workers == 1:
                print(f"  CPU time {cpu:.2f} s = {1000 * cpu / n_kf:.1f} ms per key frame -> "
                      f"{cpu / n_kf * NUSCENES_KEY_FRAMES / 60:.1f} CPU-min for {NUSCENES_KEY_FRAMES} key frames "
                      "(the wall time on an otherwise idle core)")  # fmt: skip
            print(f"nuScenes-sized, workers={workers}: {len(b.samples)} samples ({n_kf} key frames, "
                  f"{b.stats.get('nuscenes_candidates', 0):.0f} candidate objects) in {dt:.2f} s = "
                  f"{len(b.samples) / dt:.1f} samples/s, {n_kf / dt:.1f} key frames/s; "
                  f"{NUSCENES_KEY_FRAMES} key frames: {est:.1f} min")  # fmt: skip
        print(f"table load {load_s:.2f} s (once per build; scales with the dataset)")


if __name__ == "__main__":
    main()
