"""Dataset statistics of P3 samples: the paper appendix tables (as markdown) and their plots.

Tables per source: key objects per frame (0, 1, 2, 3, 4, >4, average), planning commands, key-object actions,
key-object classes and, for NAVSIM, key-object positions (Far / Middle / Near x Left / Front / Right).
Position bins: the side is the camera the box centre falls in (the stitched frame is CAM_L0 | CAM_F0 | CAM_R0, each
a third of the width after the proportional crops), the range is the object's distance (``near_m``, ``middle_m``).
"Behind" cannot occur: a key object must be visible in the front cameras. The paper's numbers (Tables 6-8 of its
appendix; classes and actions are only figures there) sit in a column beside ours when ``paper`` is true.

Example:
    >>> from autodrive_p3.types import Sample
    >>> s = Sample(sample_id="a", source="nuscenes", split="train", scene="s", frames=("f.jpg",),
    ...            image_size=(448, 252), speed=3.0, history=[(0, -1)] * 6, command="straight", future=[(0, 1)] * 6)
    >>> tables([s])["objects_per_frame"]["0"]
    1
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

from autodrive_p3.atomic import atomic_path
from autodrive_p3.types import ACTIONS, CLASSES, Sample

PER_FRAME_BINS = ("0", "1", "2", "3", "4", ">4")
COMMAND_ORDER = ("left", "right", "stop", "straight")  # the paper's column order
POSITION_RANGES = ("Far", "Middle", "Near")
POSITION_SIDES = ("Left", "Front", "Right")

# The paper's appendix (P3-CoT statistics).
PAPER: dict[str, dict[str, Any]] = {
    "nuscenes": {
        "frames": {"train": 19284, "test": 6019},
        "objects_per_frame": dict(zip(PER_FRAME_BINS, (8187, 9926, 5121, 1081, 76, 12), strict=True))
        | {"average": 0.97},
        "commands": {"left": 1299, "right": 1627, "stop": 4919, "straight": 16558},
    },
    "navsim": {
        "frames": {"train": 103288, "test": 12146},
        "objects_per_frame": dict(zip(PER_FRAME_BINS, (24675, 22915, 20172, 20794, 20793, 6085), strict=True))
        | {"average": 2.08},
        "commands": {"left": 27293, "right": 13524, "stop": 1832, "straight": 72785},
        "positions": {
            "Far": {"Left": 7915, "Front": 46909, "Right": 4530},
            "Middle": {"Left": 10601, "Front": 33908, "Right": 6558},
            "Near": {"Left": 41435, "Front": 31219, "Right": 47815},
            "Behind": 9137,
        },
    },
}


def position_bin(sample: Sample, box: Sequence[float], distance: float, near_m: float, middle_m: float):
    """(range, side) of a NAVSIM key object; see the module docstring."""
    width = sample.image_size[0]
    cx = (box[0] + box[2]) / 2
    side = POSITION_SIDES[min(2, int(3 * cx / width))] if width else "Front"
    rng = "Near" if distance <= near_m else "Middle" if distance <= middle_m else "Far"
    return rng, side


def tables(samples: Sequence[Sample], near_m: float = 10.0, middle_m: float = 25.0) -> dict[str, Any]:
    """Counts of one source's samples (all splits together, as in the paper)."""
    per_frame = Counter()
    for s in samples:
        n = len(s.key_objects)
        per_frame[str(n) if n <= 4 else ">4"] += 1
    n_obj = sum(len(s.key_objects) for s in samples)
    objs = [o for s in samples for o in s.key_objects]
    out: dict[str, Any] = {
        "frames": dict(sorted(Counter(s.split for s in samples).items())),
        "objects_per_frame": {b: per_frame.get(b, 0) for b in PER_FRAME_BINS}
        | {"average": round(n_obj / len(samples), 2) if samples else 0.0},
        "commands": {c: sum(s.command == c for s in samples) for c in COMMAND_ORDER},
        "actions": {a: sum(o.action == a for o in objs) for a in ACTIONS},
        "classes": {c: sum(o.label == c for o in objs) for c in CLASSES},
    }
    if samples and samples[0].source == "navsim":
        pos = {r: dict.fromkeys(POSITION_SIDES, 0) for r in POSITION_RANGES}
        for s in samples:
            for o in s.key_objects:
                r, side = position_bin(s, o.bbox_2d, o.distance, near_m, middle_m)
                pos[r][side] += 1
        out["positions"] = pos
    return out


def _table(title: str, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = [f"### {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(v) for v in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def markdown(source: str, t: dict[str, Any], paper: bool) -> str:
    """The appendix tables of one source; with ``paper`` the paper's row/column is added beside ours."""
    ref = PAPER[source] if paper else {}
    name = {"nuscenes": "nuScenes", "navsim": "NAVSIM"}[source]
    parts = [f"## P3 data ({name})\n"]

    def rows(key: str, order: Sequence[str]) -> list[list[Any]]:
        out = [["ours", *[t[key].get(k, 0) for k in order]]]
        if key in ref:
            out.append(["paper", *[ref[key].get(k, "") for k in order]])
        return out

    parts.append(_table("Frames per split", ["", "train", "test"], rows("frames", ("train", "test"))))
    keys = (*PER_FRAME_BINS, "average")
    parts.append(_table("Key objects per frame", ["", *keys], rows("objects_per_frame", keys)))
    parts.append(_table("Planning commands", ["", *COMMAND_ORDER], rows("commands", COMMAND_ORDER)))
    parts.append(_table("Key-object actions", ["", *ACTIONS], rows("actions", ACTIONS)))
    parts.append(_table("Key-object classes", ["", *CLASSES], rows("classes", CLASSES)))
    if "positions" in t:
        header = ["range", *[f"{s} (ours)" for s in POSITION_SIDES]]
        if "positions" in ref:
            header += [f"{s} (paper)" for s in POSITION_SIDES]
        body = []
        for r in POSITION_RANGES:
            row = [r, *[t["positions"][r][s] for s in POSITION_SIDES]]
            if "positions" in ref:
                row += [ref["positions"][r][s] for s in POSITION_SIDES]
            body.append(row)
        behind = ["Behind", "n/a", "", ""] + ([ref["positions"]["Behind"], "", ""] if "positions" in ref else [])
        parts.append(_table("Key-object positions", header, [*body, behind]))
    return "\n".join(parts)


def plot(source: str, t: dict[str, Any], path) -> None:
    """A PNG with bar charts of key objects per frame, commands, actions and classes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [
        ("key objects per frame", PER_FRAME_BINS, "objects_per_frame"),
        ("planning commands", COMMAND_ORDER, "commands"),
        ("key-object actions", ACTIONS, "actions"),
        ("key-object classes", CLASSES, "classes"),
    ]
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.2))
    for ax, (title, keys, key) in zip(axes, panels, strict=True):
        ax.bar(range(len(keys)), [t[key].get(k, 0) for k in keys], color="tab:blue")
        ax.set_xticks(range(len(keys)), keys, rotation=30, fontsize=8)
        ax.set_title(f"{source}: {title}", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
