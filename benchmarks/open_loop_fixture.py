"""Write the open-loop regression fixtures: fixed inputs and the L2 / collision outputs a scorer must reproduce.

Two kinds (tests/fixtures/reference/README.md), both checked by ``tests/unit/metrics/test_reference_fixtures.py``
against ``metrics.open_loop.evaluate`` to 1e-9:

* ``open_loop.json``: OUR ``metrics.open_loop`` outputs in both conventions, frozen (``cross_checked: false``);
* ``open_loop_stp3.json`` / ``open_loop_uniad.json`` (``--reference stp3|uniad``): the outputs of the ORIGINAL
  ``PlanningMetric`` class of ST-P3 (``stp3/metrics.py``, driven as its ``evaluate.py`` does: one metric per
  horizon over the first 2t steps, the mean over those steps) or of UniAD (``planning_metrics.py``, driven as its
  ``apis/test.py`` does, with the GT mask; the value at step 2t), imported from a source checkout on the path
  (neither is a package; they are not dependencies of this project). ST-P3 evaluates only samples with a complete
  future, so its file leaves out the masked sample; UniAD's leaves out the boxes at masked steps
  (``without_boxes_on_masked_steps``). The occupancy both are given is ``occupancy.rasterize`` of
  the stored boxes in the convention's layout (the box rasterisation is the datasets' code, not the metric's).

The two classes subclass pytorch-lightning 1.x's ``pytorch_lightning.metrics.metric.Metric``, which moved to
torchmetrics (PL 1.5 removed it): a shim maps it onto ``torchmetrics.Metric`` (dropping the removed
``compute_on_step``). Torch's default dtype is set to float64 so the reference's accumulators do not round to
float32 (in float32, UniAD's per-step L2 on these inputs is 3.2e-7 off, above the fixtures' 1e-9):

    .venv/bin/python benchmarks/open_loop_fixture.py [--out tests/fixtures/reference/open_loop.json]
    PYTHONPATH=src:.:<ST-P3 checkout> python benchmarks/open_loop_fixture.py --reference stp3
    PYTHONPATH=src:.:<UniAD checkout> python benchmarks/open_loop_fixture.py --reference uniad

(the reference environment: torch, torchmetrics, scikit-image, fvcore, pyquaternion, nuscenes-devkit for ST-P3's
imports). Inputs (seeded, 6 samples): curving ground-truth paths, predictions a lane aside with growing errors,
one sample masked after 2 s, and future boxes near both paths of the categories the two conventions keep
differently (car, pedestrian, emergency vehicle, truck; some unseen), so the two conventions' collision rates
differ. Re-run the self-regression file only for a deliberate change of the metric, and say why in the commit.
"""

from __future__ import annotations

import argparse
import importlib
import platform
import subprocess
import sys
import types
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.fixtures.reference
from autodrive_p3.metrics.occupancy import rasterize  # noqa: E402
from autodrive_p3.metrics.open_loop import CONVENTIONS, evaluate  # noqa: E402
from tests.fixtures.reference import HERE, OPEN_LOOP_SCHEMA, write  # noqa: E402

CATEGORIES = ("vehicle.car", "human.pedestrian.adult", "vehicle.emergency.police", "vehicle.truck")


def inputs(seed: int = 0, n: int = 6) -> dict:
    """pred, gt (n, 6, 2), mask (n, 6) and occupancy records with boxes on and beside the paths."""
    rng = np.random.default_rng(seed)
    t = np.arange(1, 7) * 0.5
    speed = rng.uniform(2.0, 12.0, n)
    curve = rng.uniform(-0.4, 0.4, n)
    gt = np.stack([curve[:, None] * (speed[:, None] * t) ** 2 / 10, speed[:, None] * t], axis=-1)
    drift = rng.normal(0.0, 0.3, (n, 1, 2)) * np.arange(1, 7)[None, :, None]
    pred = gt + drift + np.stack([rng.choice([-3.0, 3.0], n), np.zeros(n)], -1)[:, None]  # a lane to the side
    mask = np.ones((n, 6), bool)
    mask[-1, 4:] = False  # the scene ends after 2 s
    records = []
    for i in range(n):
        boxes = []
        for k in range(int(rng.integers(2, 7))):
            step = int(rng.integers(1, 7))
            on_pred = rng.random() < 0.7  # near the prediction (collisions) or the ground truth (excluded steps)
            x, y = (pred if on_pred else gt)[i, step - 1] + rng.normal(0.0, 0.5, 2) + [0.0, 0.5]
            boxes.append(
                {
                    "step": step,
                    "x": float(x),
                    "y": float(y),
                    "yaw": float(rng.uniform(-np.pi, np.pi)),
                    "length": float(rng.uniform(1.0, 5.0)),
                    "width": float(rng.uniform(0.6, 2.2)),
                    "category": CATEGORIES[k % len(CATEGORIES)],
                    "seen": bool(rng.random() < 0.8),
                }
            )
        records.append({"metric_ref": f"sample{i}", "valid": mask[i].tolist(), "boxes": boxes})
    return {"pred": pred, "gt": gt, "mask": mask, "records": records}


def expected(data: dict) -> dict:
    """{convention: evaluate(...)} on the stored inputs (occupancy rasterised per convention)."""
    out = {}
    for conv in CONVENTIONS:
        occ, valid = rasterize(data["records"], conv)
        r = evaluate(np.asarray(data["pred"]), np.asarray(data["gt"]), occ, valid, convention=conv)
        out[conv] = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in r.items()}
    return out


def _commit(path: str = ".") -> str:
    try:
        out = subprocess.run(["git", "-C", path, "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return out.stdout.strip()


def _package(name: str, path: Path | None = None) -> types.ModuleType:
    """An empty package in sys.modules (so importing a module below it skips the package's heavy __init__)."""
    mod = types.ModuleType(name)
    mod.__path__ = [str(path)] if path is not None else []
    sys.modules[name] = mod
    return mod


def _legacy_metric_shim() -> None:
    """``pytorch_lightning.metrics`` (PL < 1.5) as torchmetrics: the names stp3/metrics.py and UniAD import."""
    import torchmetrics

    class Metric(torchmetrics.Metric):
        def __init__(self, compute_on_step: bool = False, **kwargs):  # the argument PL 1.x took, removed since
            super().__init__(**kwargs)

    def _unused(*args, **kwargs):  # imported by stp3/metrics.py for its IoU metrics; the planning metric never calls
        raise NotImplementedError

    try:
        importlib.import_module("pytorch_lightning")
    except ImportError:
        _package("pytorch_lightning")
    _package("pytorch_lightning.metrics")
    _package("pytorch_lightning.metrics.metric").Metric = Metric
    _package("pytorch_lightning.metrics.functional")
    _package("pytorch_lightning.metrics.functional.classification").stat_scores_multiple_classes = _unused
    _package("pytorch_lightning.metrics.functional.reduction").reduce = _unused


def _checkout(relative: str) -> Path:
    for entry in sys.path:
        if entry and (Path(entry) / relative).is_file():
            return Path(entry)
    sys.exit(f"open_loop_fixture: {relative} not found on the path (PYTHONPATH=src:.:<checkout>)")


_UNIAD_PLANNING = "projects/mmdet3d_plugin/uniad/dense_heads"


def reference_metric(name: str):
    """(factory of the reference PlanningMetric: n_future -> metric, checkout root)."""
    _legacy_metric_shim()
    if name == "stp3":
        root = _checkout("stp3/metrics.py")
        cfg = importlib.import_module("stp3.config").get_cfg()  # its defaults: the 200 x 200 grid, ego 1.85 x 4.084
        cls = importlib.import_module("stp3.metrics").PlanningMetric
        return (lambda n_future: cls(cfg, n_future)), root
    root = _checkout(f"{_UNIAD_PLANNING}/planning_head_plugin/planning_metrics.py")
    parts = _UNIAD_PLANNING.split("/")
    for i in range(1, len(parts) + 1):
        _package(".".join(parts[:i]), root.joinpath(*parts[:i]))
    occ = _package(".".join(parts + ["occ_head_plugin"]), root / _UNIAD_PLANNING / "occ_head_plugin")
    utils = importlib.import_module(occ.__name__ + ".utils")
    occ.calculate_birds_eye_view_parameters, occ.gen_dx_bx = utils.calculate_birds_eye_view_parameters, utils.gen_dx_bx
    _package(".".join(parts + ["planning_head_plugin"]), root / _UNIAD_PLANNING / "planning_head_plugin")
    cls = importlib.import_module(".".join(parts + ["planning_head_plugin", "planning_metrics"])).PlanningMetric
    return (lambda n_future: cls(n_future)), root


def reference_expected(data: dict, name: str) -> tuple[dict, Path]:
    """The reference PlanningMetric's outputs on ``data`` in our keys (``evaluate``'s), and the checkout."""
    import torch

    torch.set_default_dtype(torch.float64)
    make, root = reference_metric(name)
    occ, valid = rasterize(data["records"], name)
    pred, gt = (torch.from_numpy(np.asarray(data[k], dtype=np.float64)) for k in ("pred", "gt"))
    occ_t = torch.from_numpy(occ)
    out: dict = {"n_samples": len(pred)}
    if name == "stp3":  # evaluate.py: PlanningMetric(cfg, 2t) over the first 2t steps; value = mean over them
        for t in (1, 2, 3):
            m = make(2 * t)
            m.update(pred[:, : 2 * t].clone(), gt[:, : 2 * t].clone(), occ_t[:, : 2 * t])
            r = m.compute()
            out[f"l2_{t}s"], out[f"collision_{t}s"] = float(r["L2"].mean()), float(r["obj_box_col"].mean())
    else:  # apis/test.py: one PlanningMetric() over 6 steps with the GT mask (per coordinate); value at step 2t
        m = make(6)
        mask = torch.from_numpy(np.repeat(valid[..., None], 2, axis=-1).astype(np.float64))
        m.update(pred.clone(), gt.clone(), mask, occ_t)
        r = m.compute()
        for t in (1, 2, 3):
            out[f"l2_{t}s"], out[f"collision_{t}s"] = float(r["L2"][2 * t - 1]), float(r["obj_box_col"][2 * t - 1])
    out["l2_per_step"], out["collision_per_step"] = r["L2"].tolist(), r["obj_box_col"].tolist()
    return out, root


def without_boxes_on_masked_steps(data: dict) -> dict:
    """The inputs less the boxes at masked steps, which no nuScenes record has (a masked step has no sample).

    UniAD's collision count does not read the mask; ours leaves masked steps out. On a box at a masked step the
    two differ (measured on ``inputs()``: collision at step 5, 1/3 UniAD vs 1/6 ours); on real records they cannot.
    """
    records = [dict(r, boxes=[b for b in r["boxes"] if r["valid"][b["step"] - 1]]) for r in data["records"]]
    return dict(data, records=records)


def complete_only(data: dict) -> dict:
    """The samples whose whole future exists (ST-P3's evaluation set)."""
    keep = np.asarray(data["mask"], dtype=bool).all(axis=1)
    idx = np.nonzero(keep)[0]
    return {
        "pred": np.asarray(data["pred"])[idx],
        "gt": np.asarray(data["gt"])[idx],
        "mask": np.asarray(data["mask"])[idx],
        "records": [data["records"][i] for i in idx],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="default: tests/fixtures/reference/open_loop[_REF].json")
    ap.add_argument("--reference", choices=CONVENTIONS, default=None, help="score with ST-P3's / UniAD's own class")
    args = ap.parse_args()
    data = inputs()
    if args.reference is None:
        source = {
            "scorer": "autodrive_p3.metrics.open_loop (self-regression, not yet cross-checked against ST-P3 / UniAD)",
            "cross_checked": False,
        }
        out = expected(data)
    else:
        data = complete_only(data) if args.reference == "stp3" else without_boxes_on_masked_steps(data)
        ref, root = reference_expected(data, args.reference)
        import torch

        source = {
            "scorer": {
                "stp3": "ST-P3 stp3/metrics.py PlanningMetric, as evaluate.py drives it",
                "uniad": "UniAD planning_head_plugin/planning_metrics.py PlanningMetric, as apis/test.py drives it",
            }[args.reference],
            "cross_checked": True,
            "reference_commit": _commit(str(root)),
            "torch": torch.__version__,
            "torch_default_dtype": "float64",
        }
        out = {args.reference: ref}
    source |= {
        "commit": _commit(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "command": " ".join(["python", *sys.argv]),
    }
    path = args.out or HERE / (f"open_loop_{args.reference}.json" if args.reference else "open_loop.json")
    write(path, {"schema": OPEN_LOOP_SCHEMA, "source": source, **data, "expected": out})
    print(f"open_loop_fixture: wrote {path} ({path.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
