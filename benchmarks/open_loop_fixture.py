"""Write the open-loop self-regression fixture: fixed inputs and OUR ``metrics.open_loop`` outputs (both conventions).

The ST-P3 and UniAD evaluation code is not installed here, so the expected values are this project's own outputs,
frozen (``source.cross_checked = false``): a refactor that moves an L2 or a collision rate fails
``tests/unit/metrics/test_reference_fixtures.py``. Re-run only for a deliberate change of the metric, and say why
in the commit:

    .venv/bin/python benchmarks/open_loop_fixture.py [--out tests/fixtures/reference/open_loop.json]

Inputs (seeded, 6 samples): curving ground-truth paths, predictions a lane aside with growing errors, one sample
masked after 2 s, and future boxes near both paths of the categories the two conventions keep differently (car,
pedestrian, emergency vehicle, truck; some unseen), so the two conventions' collision rates differ.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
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


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=HERE / "open_loop.json")
    args = ap.parse_args()
    data = inputs()
    fixture = {
        "schema": OPEN_LOOP_SCHEMA,
        "source": {
            "scorer": "autodrive_p3.metrics.open_loop (self-regression, not yet cross-checked against ST-P3 / UniAD)",
            "cross_checked": False,
            "commit": _commit(),
            "numpy": np.__version__,
            "command": "python benchmarks/open_loop_fixture.py",
        },
        **data,
        "expected": expected(data),
    }
    write(args.out, fixture)
    print(f"open_loop_fixture: wrote {args.out} ({args.out.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
