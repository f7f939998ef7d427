"""``autodrive-p3 gallery --predictions F --out DIR``: a static HTML page of a model's answers, one card per sample.

Each card: the clip's frames, the front (last) frame with the GT key-object boxes (yellow) and the model's boxes
(cyan, dashed) with labels and actions, a bird's-eye view of history (grey), GT future (red) and the model's plan
(blue; the constant-velocity fallback for an unparsable answer, as the stage scored it), the per-sample scores,
the parse failure if any, and the three think sections and answers. The page sorts by error (mean L2 to the GT
future) and filters by command and failure reason; the query string sets the initial view
(``index.html?sort=l2_desc&command=left&failure=missing_tag``).

No network: the frames are copied under ``DIR/frames/``, the script and the styles are inline, the drawings SVG.
Scores come from :func:`autodrive_p3.evaluation.predictions.score_records` (the evaluate stage's rules), plus the
per-sample PDMS columns a stage predictions file carries.
"""

from __future__ import annotations

import html
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from autodrive_p3.answer import ANSWER_TAGS, TAGS
from autodrive_p3.atomic import write_text
from autodrive_p3.data.show import overlay, sections
from autodrive_p3.data.store import read_samples
from autodrive_p3.evaluation.predictions import read_predictions, score_records
from autodrive_p3.types import Sample

SCORES = ("l2_mean", "perception", "prediction", "pdms_v1", "epdms_v2", "epdms_v2_hpf", "latency_s", "new_tokens")
BEV_PX = 240  # side of the BEV square (pixels)


def _fmt(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def _box_svg(box, color: str, dashed: bool, label: str) -> str:
    x1, y1, x2, y2 = box
    dash = ' stroke-dasharray="4 3"' if dashed else ""
    text = html.escape(label)
    return (
        f'<rect x="{x1}" y="{y1}" width="{x2 - x1}" height="{y2 - y1}" fill="none" stroke="{color}" '
        f'stroke-width="2"{dash}/><text x="{x1}" y="{y2 + 12 if dashed else y1 - 3}" fill="{color}" '
        f'font-size="11">{text}</text>'
    )


def _bev_svg(sample: Sample, plan) -> str:
    """History, GT future and plan in the answer frame (x right, y forward, one scale), all of them in view."""
    shown = [np.asarray(sample.history, float).reshape(-1, 2), np.asarray(sample.future, float).reshape(-1, 2)]
    if plan is not None:
        shown.append(plan)
    pts = np.vstack([*shown, [[0.0, -5.0], [0.0, 10.0]]])
    lo, hi = float(pts[:, 1].min()) - 2, float(pts[:, 1].max()) + 2
    scale = BEV_PX / max(hi - lo, 2 * (float(np.abs(pts[:, 0]).max()) + 2))

    def xy(p):
        return f"{BEV_PX / 2 + p[0] * scale:.1f},{BEV_PX - (p[1] - lo) * scale:.1f}"

    def line(points, color, dash=""):
        pts = " ".join(xy(p) for p in points)
        return f'<polyline points="{pts}" fill="none" stroke="{color}" stroke-width="2"{dash}/>' if pts else ""

    x0, y0 = (float(v) for v in xy((-0.925, 2.584)).split(","))  # the ego box: 1.85 x 4.08 m, rear axle at 0
    ego = (
        f'<rect x="{x0}" y="{y0}" width="{1.85 * scale:.1f}" height="{4.08 * scale:.1f}" fill="#4a7fd4" opacity=".5"/>'
    )
    parts = [ego, line(sample.history, "#999"), line(sample.future, "#d22")]
    if plan is not None:
        parts.append(line(plan.tolist(), "#26c", ' stroke-dasharray="5 3"'))
    return (
        f'<svg class="bev" width="{BEV_PX}" height="{BEV_PX}" viewBox="0 0 {BEV_PX} {BEV_PX}">{"".join(parts)}</svg>'
    )


def _card(i: int, sample: Sample, record: dict[str, Any], row: dict[str, Any], frames: list[str]) -> str:
    answer = overlay({**record, "planning": row["planning"], "fallback": row["fallback"]}, sample)
    w, h = sample.image_size
    boxes = [_box_svg(o.bbox_2d, "#fd0", False, f"{o.label}: {o.action}") for o in sample.key_objects]
    boxes += [_box_svg(b, "#0ee", True, label) for b, label in answer.boxes]
    front = (
        f'<div class="front" style="width:{w}px;height:{h}px"><img src="{frames[-1]}" width="{w}" height="{h}">'
        f'<svg width="{w}" height="{h}" viewBox="0 0 {w} {h}">{"".join(boxes)}</svg></div>'
    )
    strip = "".join(
        f'<img src="{f}" height="48" title="t-{(len(frames) - 1 - k) * 0.5:.1f}s">' for k, f in enumerate(frames)
    )
    failure = row["failure"] or "parsed"
    scores = "".join(f"<tr><th>{k}</th><td>{_fmt(row.get(k, record.get(k)))}</td></tr>" for k in SCORES
                     if k in row or k in record)  # fmt: skip
    raw = record.get("text") or record.get("completion")
    found = sections(raw)
    text = "".join(
        f"<h4>{t}</h4><pre>{html.escape(found.get(t, '(absent)'))}</pre>"
        for t in TAGS
        if t in found or t in ANSWER_TAGS
    )
    if raw is not None and not row["parsed"]:
        text += f"<h4>raw answer</h4><pre>{html.escape(raw)}</pre>"
    l2 = row["l2_mean"]
    return f"""<div class="card" id="card-{i}" data-id="{html.escape(sample.sample_id)}" data-l2="{l2:.6f}"
 data-command="{sample.command}" data-failure="{html.escape(failure)}">
<h3>{html.escape(sample.sample_id)}
<small>{sample.source}, command {sample.command}, speed {sample.speed:.1f} m/s</small></h3>
<p class="status {"ok" if row["parsed"] else "bad"}">{html.escape(answer.note)} &middot; L2 {l2:.2f} m</p>
<div class="strip">{strip}</div>
<div class="views">{front}{_bev_svg(sample, answer.plan)}<table class="scores">{scores}</table></div>
<details><summary>think sections and answers</summary>{text}</details>
</div>"""


PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ font-family: sans-serif; margin: 1em; background: #f4f4f4; color: #222; }}
.controls {{ position: sticky; top: 0; background: #fff; padding: .5em; border-bottom: 1px solid #ccc; z-index: 1; }}
.card {{ background: #fff; margin: 1em 0; padding: .5em 1em; border-radius: 6px; box-shadow: 0 1px 3px #0003; }}
.card[hidden] {{ display: none; }}
.status.ok {{ color: #187a2f; }} .status.bad {{ color: #b3261e; }}
.views {{ display: flex; gap: 1em; align-items: flex-start; flex-wrap: wrap; }}
.front {{ position: relative; }} .front svg {{ position: absolute; left: 0; top: 0; }}
.bev {{ background: #fafafa; border: 1px solid #ddd; }}
.strip img {{ margin-right: 2px; }}
.scores th {{ text-align: left; padding-right: 1em; font-weight: normal; color: #555; }}
pre {{ white-space: pre-wrap; background: #f8f8f8; padding: .3em; margin: 0; }}
</style></head><body>
<div class="controls">
<b>{title}</b> &middot; <span id="count"></span> &middot;
sort <select id="sort"><option value="l2_desc">error, worst first</option><option value="l2_asc">error, best
first</option><option value="id">sample id</option></select>
command <select id="command"><option value="">all</option>{commands}</select>
failure <select id="failure"><option value="">all</option>{failures}</select>
<span class="legend">GT boxes / future: yellow / red; model: cyan / blue; history: grey</span>
</div>
<div id="cards">
{cards}
</div>
<script>
(function () {{
  const cards = Array.from(document.querySelectorAll(".card"));
  const sel = (id) => document.getElementById(id);
  function apply() {{
    const sort = sel("sort").value, command = sel("command").value, failure = sel("failure").value;
    const key = (c) => parseFloat(c.dataset.l2);
    const order = cards.slice().sort((a, b) => sort === "id" ? a.dataset.id.localeCompare(b.dataset.id)
      : sort === "l2_asc" ? key(a) - key(b) : key(b) - key(a));
    let shown = 0;
    for (const c of order) {{
      c.hidden = (command && c.dataset.command !== command) || (failure && c.dataset.failure !== failure);
      shown += c.hidden ? 0 : 1;
      sel("cards").appendChild(c);
    }}
    sel("count").textContent = shown + " of " + cards.length + " samples";
  }}
  const query = new URLSearchParams(location.search);
  for (const id of ["sort", "command", "failure"]) {{
    if (query.has(id)) sel(id).value = query.get(id);
    sel(id).addEventListener("change", apply);
  }}
  apply();
}})();
</script>
</body></html>
"""


def build_gallery(predictions: str | Path, samples_files: list[Path], out: str | Path, root: str | Path = ".") -> Path:
    """Write ``out/index.html`` (+ ``out/frames/``) for every record of ``predictions``; returns the page's path.

    ``samples_files``: where the records' samples are looked up (the first file holding an id wins); ``root``:
    where sample frame paths are relative to. A record whose sample is in none of them raises, naming both.
    """
    records = read_predictions(predictions)
    by_id: dict[str, Sample] = {}
    for f in samples_files:
        if Path(f).exists():
            for s in read_samples(f):
                by_id.setdefault(s.sample_id, s)
    missing = [r["sample_id"] for r in records if r["sample_id"] not in by_id]
    if missing:
        names = ", ".join(str(f) for f in samples_files)
        raise KeyError(f"{predictions}: sample {missing[0]!r} ({len(missing)} in all) is in none of {names}")
    samples = [by_id[r["sample_id"]] for r in records]
    rows = score_records(records, samples)
    out = Path(out)
    frames_dir = out / "frames"
    shutil.rmtree(frames_dir, ignore_errors=True)
    frames_dir.mkdir(parents=True)
    cards = []
    for i, (s, rec, row) in enumerate(zip(samples, records, rows, strict=True)):
        copied = []
        for k, rel in enumerate(s.frames):
            src = Path(root) / rel
            if not src.is_file():
                raise FileNotFoundError(f"{src}: frame {k} of sample {s.sample_id} not found (--root {root})")
            name = f"{i}_{k}{src.suffix}"
            shutil.copy2(src, frames_dir / name)
            copied.append(f"frames/{name}")
        cards.append(_card(i, s, rec, row, copied))
    failures = sorted({r["failure"] or "parsed" for r in rows})
    commands = sorted({s.command for s in samples})
    page = PAGE.format(
        title=html.escape(f"{Path(predictions).name}: {len(records)} answers"),
        commands="".join(f'<option value="{c}">{c}</option>' for c in commands),
        failures="".join(f'<option value="{html.escape(f)}">{html.escape(f)}</option>' for f in failures),
        cards="\n".join(cards),
    )
    index = out / "index.html"
    write_text(index, page)
    return index
