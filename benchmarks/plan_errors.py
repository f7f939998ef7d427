"""Where a model's plans go wrong: per-section answer loss and the worst plans on held-out samples (text prompts).

The diagnosis of docs/demo.md ("Where the plans go wrong"). For a model folder (e.g. one that
``bench_text_warmup.py --save`` wrote), on the held-out samples of ``bench_text_warmup.held_out`` (the ``val`` split
if the data has one; never test): the mean token loss inside each answer section (teacher-forced, the warm-up's
text prompt), then per benchmark the greedy plans' mean / median L2 against constant velocity's, the share of
samples planned better than constant velocity, and the worst plans' forward coordinates beside the truth and the
history.

    python benchmarks/plan_errors.py MODEL [--data data] [--held-out 40] [--worst 5]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from bench_text_warmup import answer, held_out  # noqa: E402

from autodrive_p3.answer import parse  # noqa: E402
from autodrive_p3.evaluation.baselines import constant_velocity  # noqa: E402
from autodrive_p3.policy.model import load_policy  # noqa: E402
from autodrive_p3.training.sft import IGNORE, text_example  # noqa: E402
from autodrive_p3.types import HORIZON  # noqa: E402

SECTIONS = ("perception", "prediction", "planning")


def section_losses(model, proc, samples) -> dict[str, tuple[float, int]]:
    """Mean teacher-forced token loss inside each ``<answer_*>`` section, and its token count."""
    tok, losses = proc.tokenizer, {s: [] for s in SECTIONS}
    for s in samples:
        ids, labels = text_example(proc, s, "fast")
        with torch.inference_mode():
            logp = torch.log_softmax(model(input_ids=torch.tensor([ids])).logits[0, :-1].float(), -1)
        text = ""
        for p in (torch.tensor(labels[1:]) != IGNORE).nonzero().flatten().tolist():
            piece = tok.decode([labels[p + 1]])
            open_ = [n for n in SECTIONS if text.rfind(f"<answer_{n}>") > text.rfind(f"</answer_{n}>")]
            name = open_[0] if open_ else next((n for n in SECTIONS if f"<answer_{n}>" in piece), None)
            if name:
                losses[name].append(-float(logp[p, labels[p + 1]]))
            text += piece
    return {k: (round(float(np.mean(v)), 3) if v else float("nan"), len(v)) for k, v in losses.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model")
    ap.add_argument("--data", default="data")
    ap.add_argument("--held-out", type=int, default=40)
    ap.add_argument("--worst", type=int, default=5)
    ap.add_argument("--max-new-tokens", type=int, default=420)
    a = ap.parse_args()
    model, proc = load_policy(a.model)
    model.eval()
    _, val = held_out(a.data, a.held_out)
    print("answer-section token loss (mean, tokens):", section_losses(model, proc, val))
    for src in ("nuscenes", "navsim"):
        vs = [s for s in val if s.source == src]
        texts = [t for i in range(0, len(vs), 8) for t in answer(model, proc, vs[i : i + 8], a.max_new_tokens)]
        rows = []
        for s, t in zip(vs, texts, strict=True):
            parsed = parse(t, n_waypoints=HORIZON[src])
            if parsed.ok:
                gt, cv = np.asarray(s.future), np.asarray(constant_velocity(s))
                plan = np.asarray([p[:2] for p in parsed.planning])
                err, cv_err = np.linalg.norm(plan - gt, axis=-1).mean(), np.linalg.norm(cv - gt, axis=-1).mean()
                rows.append((err, cv_err, s, plan))
        e, c = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
        print(
            f"{src}: {len(rows)}/{len(vs)} parsed; L2 mean {e.mean():.3f} median {np.median(e):.3f}; "
            f"constant velocity mean {c.mean():.3f} median {np.median(c):.3f}; better than it {np.mean(e < c):.2f}"
        )
        for err, cv_err, s, plan in sorted(rows, key=lambda r: -r[0])[: a.worst]:
            print(f"  L2 {err:.2f} (cv {cv_err:.2f}) speed {s.speed:.2f} command {s.command}")
            print("    history y", [round(p[1], 2) for p in s.history])
            print("    truth   y", [round(p[1], 2) for p in s.future])
            print("    plan    y", [round(float(p[1]), 2) for p in plan])


if __name__ == "__main__":
    main()
