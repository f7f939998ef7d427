"""Every policy of ``closed_loop.policies`` drives the held-out episodes; metrics, a table and GIFs are written.

The ``closed_loop`` stage and ``autodrive-p3 drive`` both call :func:`run_closed_loop`. A policy is ``expert``
(the world's own driver, :mod:`~autodrive_p3.evaluation.closed_loop`), a baseline (``constant_velocity``,
``ego_mlp`` fitted on the NAVSIM train split) or a model folder / registry reference resolved and built exactly
as evaluation does (``evaluation.run.resolve_model`` and ``make_policy``: its trained mode, its derived
generation budget, a GRPO variant's prompt inputs).

Writes under ``out``: ``metrics.json`` (per policy: the :data:`HEADLINE` of :func:`closed_loop_metrics.aggregate`),
``all_metrics.json`` (all of it), ``episodes.json``
(every episode's metrics), ``closed_loop.md`` (the table), ``timings.json`` (wall clock: not a DVC metric, so
identical results leave dvc.lock unchanged) and ``gifs/<policy>_e<episode>.gif`` (camera + BEV with the plan).
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from autodrive_p3.atomic import write_text
from autodrive_p3.boxes import box_corners
from autodrive_p3.config import Params
from autodrive_p3.data.store import read_samples
from autodrive_p3.evaluation.baselines import BaselinePolicy
from autodrive_p3.evaluation.closed_loop import (
    DECISION_STEPS,
    WARMUP_STEPS,
    Episode,
    check_seed,
    drive,
    expert_progress,
)
from autodrive_p3.evaluation.closed_loop_metrics import aggregate, ego_corners, episode_metrics
from autodrive_p3.evaluation.run import make_policy, prompt_inputs, resolve_model
from autodrive_p3.tracking import write_metrics
from autodrive_p3.world.sim import DT

# The DVC metric per policy (every aggregate is in all_metrics.json, every episode in episodes.json)
HEADLINE = (
    "driving_score", "route_completion", "infraction_penalty", "progress_ratio", "collisions_per_km",
    "collisions_at_fault_per_km", "red_light_violations", "offroad_rate", "ttc_rate", "comfort_rate",
    "unparsable_rate", "episodes",
)  # fmt: skip
TABLE_COLUMNS = (
    ("driving_score", "DS", "{:.3f}"), ("route_completion", "RC", "{:.3f}"),
    ("infraction_penalty", "IP", "{:.3f}"), ("progress_ratio", "progress/expert", "{:.2f}"),
    ("collisions_at_fault_per_km", "at-fault coll./km", "{:.1f}"), ("collisions_per_km", "coll./km", "{:.1f}"),
    ("red_light_violations", "red lights", "{:.0f}"), ("offroad_rate", "off-road", "{:.3f}"),
    ("ttc_rate", "TTC<1s", "{:.3f}"), ("comfort_rate", "comfort", "{:.3f}"),
    ("unparsable_rate", "unparsable", "{:.3f}"), ("episodes", "episodes", "{:.0f}"),
)  # fmt: skip


def make_closed_loop_policy(name: str, params: Params, samples: str | Path, root: str | Path = "."):
    """``(policy, mode, history)`` of a policy name: ``expert``, a baseline or a model (evaluation's resolution)."""
    if name == "expert":
        return BaselinePolicy("gt"), params.evaluate.modes[0], True
    resolved, folder = resolve_model(name, params.common.models_dir, params.tracking.uri)
    train = {"navsim": [s for s in read_samples(samples) if s.split == "train"]}
    if folder is None:
        mode = params.evaluate.modes[0]
    else:
        from autodrive_p3.policy.trained_mode import resolve_mode

        mode = resolve_mode(folder, "auto", "closed_loop.policies", default=params.evaluate.modes[0])
    policy = make_policy(resolved, folder, params, train, root=root, mode=mode)
    return policy, mode, prompt_inputs(resolved, params)[0]


def run_closed_loop(params: Params, out: str | Path, samples: str | Path, root: str | Path = ".",
                    policies: tuple[str, ...] | None = None, params_file: str | Path = "params.yaml",
                    ) -> dict[str, dict[str, float]]:  # fmt: skip
    """Drive every policy (default ``closed_loop.policies``); write the reports; return the per-policy metrics.

    ``params_file`` names the file in errors about ``params`` (the scenario seed).
    """
    check_seed(params, str(params_file))
    cfg, out = params.closed_loop, Path(out)
    goals = [expert_progress(params, i) for i in range(cfg.episodes)]  # once, shared by every policy
    frames_dir = out / ".frames"
    metrics, rows, timings = {}, [], {}
    for name in policies or cfg.policies:
        policy, mode, history = make_closed_loop_policy(name, params, samples, root)
        t0 = time.perf_counter()
        run = drive(policy, name, params, mode, history, frames_dir, cfg.gifs, goals)
        eps = [episode_metrics(ep, cfg.penalties) for ep in run.episodes]
        metrics[name] = aggregate(eps)
        rows += [{"policy": name, **r} for r in eps]
        sim_seconds = sum(ep.n_steps * DT for ep in run.episodes)
        timings[name] = {"wall_s": time.perf_counter() - t0, "sim_wall_s": run.sim_s, "policy_wall_s": run.policy_s,
                         "simulated_s": sim_seconds}  # fmt: skip
        for ep in run.episodes[: cfg.gifs]:
            write_gif(ep, out / "gifs" / f"{name.replace('/', '_')}_e{ep.index:04d}.gif")
    shutil.rmtree(frames_dir, ignore_errors=True)
    write_metrics(out / "metrics.json", {name: {k: m[k] for k in HEADLINE} for name, m in metrics.items()})
    write_metrics(out / "all_metrics.json", metrics)
    write_text(out / "episodes.json", json.dumps(rows, indent=1, sort_keys=True) + "\n")
    write_text(out / "timings.json", json.dumps(timings, indent=2, sort_keys=True) + "\n")
    write_text(out / "closed_loop.md", table(metrics, params))
    return metrics


def table(metrics: dict[str, dict[str, float]], params: Params) -> str:
    """The markdown table of every policy (docs/closed-loop.md explains the columns)."""
    cfg = params.closed_loop
    head = [
        "# Closed-loop driving (reactive synthetic world)", "",
        f"{cfg.episodes} held-out episodes (seed {cfg.seed}), {cfg.duration_s:g} s of control each after a 1.5 s "
        "warm-up; DS = route completion x infraction penalty (docs/closed-loop.md).", "",
        "| policy | " + " | ".join(c[1] for c in TABLE_COLUMNS) + " |",
        "|---|" + "---:|" * len(TABLE_COLUMNS),
    ]  # fmt: skip
    for name, m in metrics.items():
        head.append(f"| {name} | " + " | ".join(f.format(m[k]) for k, _, f in TABLE_COLUMNS) + " |")
    return "\n".join(head) + "\n"


# ---- GIFs -----------------------------------------------------------------------------------------------------------

BEV_M = (60.0, 30.0)  # metres shown ahead / to each side of the ego
BEV_PX = 5  # pixels per metre
CLS_COLOURS = {"pedestrian": (40, 90, 230), "bicycle": (220, 20, 60), "motorcycle": (255, 61, 99)}
LIGHT_COLOURS = {"red": (230, 30, 30), "yellow": (240, 200, 40), "green": (40, 200, 80)}


def bev(ep: Episode, k: int, plan: np.ndarray | None) -> Image.Image:
    """A bird's-eye view at step ``k``: ego-centred, forward up; map, actors, the ego (green) and its plan."""
    ahead, side = BEV_M
    w, h = int(2 * side * BEV_PX), int((ahead + 15.0) * BEV_PX)
    img = Image.new("RGB", (w, h), (225, 228, 220))
    draw = ImageDraw.Draw(img)
    x0, y0, yaw = ep.rec.ego[k, :3]
    c, s = np.cos(yaw), np.sin(yaw)

    def px(pts: np.ndarray) -> list[tuple[float, float]]:
        d = np.asarray(pts, float)[..., :2] - (x0, y0)
        fwd, left = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]
        return list(zip((w / 2 - left * BEV_PX).tolist(), (ahead * BEV_PX - fwd * BEV_PX).tolist(), strict=True))

    m = ep.scene.map
    for _, poly in m.roadblocks.values():
        draw.polygon(px(poly), fill=(120, 120, 124))
    for _, layer, poly in m.areas:
        draw.polygon(px(poly), fill=(110, 110, 114) if layer == "INTERSECTION" else (150, 150, 150))
    draw.line(px(ep.scene.ego.path.xy), fill=(200, 200, 120), width=1)
    for s_line, light in ep.scene.ego.stop_lines:
        p = ep.scene.ego.path.pose(s_line)
        n = np.array([-np.sin(p[2]), np.cos(p[2])]) * 1.8
        draw.line(px(np.array([p[:2] - n, p[:2] + n])), fill=LIGHT_COLOURS[ep.rec.lights[light][k]], width=3)
    poses, dims = ep.rec.poses[k], ep.rec.dims
    for i in range(1, len(poses)):
        if abs(poses[i, 0] - x0) > 90 or abs(poses[i, 1] - y0) > 90:
            continue
        corners = box_corners(*poses[i], *dims[i])
        draw.polygon(px(corners), fill=CLS_COLOURS.get(ep.rec.cls[i], (250, 160, 40)), outline=(30, 30, 30))
    if plan is not None:
        draw.line(px(np.vstack([ep.rec.ego[k, :2], plan[:, :2]])), fill=(220, 0, 200), width=3)
    draw.polygon(px(ego_corners(ep.rec.ego[k][None])[0]), fill=(30, 170, 60), outline=(0, 0, 0))
    draw.text((4, 4), f"t={k * 0.1:.1f}s v={ep.rec.ego[k, 3]:.1f}m/s", fill=(0, 0, 0))
    return img


def write_gif(ep: Episode, path: Path) -> None:
    """Camera (the policy's stitched frame) above the BEV, one frame per 0.5 s, plans from the decisions."""
    plans = dict(ep.rec.plans)
    images = ep.images
    frames = []
    for j, k in enumerate(range(0, ep.n_steps, DECISION_STEPS)):
        view = bev(ep, k, plans.get(k) if k >= WARMUP_STEPS else None)
        cam = images[j] if j < len(images) else Image.new("RGB", (672, 168))
        canvas = Image.new("RGB", (max(cam.width, view.width), cam.height + view.height), (255, 255, 255))
        canvas.paste(cam, (0, 0))
        canvas.paste(view, ((canvas.width - view.width) // 2, cam.height))
        frames.append(canvas.quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.gif")
    frames[0].save(tmp, save_all=True, append_images=frames[1:], duration=int(DECISION_STEPS * 100), loop=0)
    tmp.replace(path)
