"""How far text-only training takes the tiny model: greedy parse rate, plan L2 and perception on held-out scenes.

The lever study of docs/demo.md ("Levers measured"). Trains a copy of a base model folder with the SFT stage's own
text warm-up (``training.sft.text_warmup``: the prompt without its video, loss on the answer, optionally a share of
synthetic ego motion), and every ``--eval-every`` steps answers held-out samples greedily from the text prompt.
Held-out = the ``val`` split if the data has one, else every 5th train scene (never the test split).

Run from a workspace that holds ``data/p3`` and a base model, e.g.
    python benchmarks/bench_text_warmup.py --model models/base --steps 1000 --mix 0.5
Prints one line per evaluation: step, mean loss of the last 50 steps, seconds, and per benchmark
``parse`` / ``l2`` (mean over waypoints, m; unparsable answers planned by constant velocity) / ``cv_l2`` / ``perc``.
With ``--history-dropout F`` that share of the train samples loses its history (``sft.history_dropout``) and every
evaluation also answers the held-out samples without theirs (``<benchmark>/no_history``: the no_history ablation's
prompt).
"""

from __future__ import annotations

import argparse
import math
import random
import time

import numpy as np
import torch

from autodrive_p3.answer import parse
from autodrive_p3.config import TextWarmupConfig, load_params
from autodrive_p3.data.prompts import messages
from autodrive_p3.data.sources import read_split
from autodrive_p3.evaluation.baselines import constant_velocity
from autodrive_p3.metrics.scores import perception_score
from autodrive_p3.policy.model import load_policy
from autodrive_p3.training.sft import text_warmup, with_history_dropout
from autodrive_p3.types import HORIZON

# The Fourier number-embedding lever (``--number-scale`` > 0; measured, not shipped: docs/demo.md): a stand-in for
# the numeric structure a pretrained LLM's number tokens carry. Pretrained LLMs' number embeddings hold Fourier
# features of the value (periods 2, 5, 10, ...), which their addition circuits read; models trained from scratch
# without them learn arithmetic far worse (Zhou et al., "Pre-trained Large Language Models Use Fourier Features to
# Compute Addition", NeurIPS 2024). Every token that is 1-3 digits gets, in a random 36-dimensional subspace,
# cos / sin of its value as an integer part (periods _INT_PERIODS) and as a fraction part ("5" = .5, "05" = .05:
# periods _FRACTION_PERIODS), the integer value / 1000 and its digit count, in the input embedding and in the
# output head (so a near miss in value is a near miss in logit too).
_INT_PERIODS = (1000, 500, 200, 100, 50, 20, 10, 5, 2)
_FRACTION_PERIODS = (2.0, 1.0, 0.5, 0.2, 0.1, 0.05, 0.02)


def _number_features(digits: str) -> list[float]:
    value, fraction = int(digits), int(digits) / 10 ** len(digits)
    out = [value / 1000.0]
    for p in _INT_PERIODS:
        out += [math.cos(2 * math.pi * value / p), math.sin(2 * math.pi * value / p)]
    for q in _FRACTION_PERIODS:
        out += [math.cos(2 * math.pi * fraction / q), math.sin(2 * math.pi * fraction / q)]
    return out + [float(len(digits) == k) for k in (1, 2, 3)]


def number_tokens(tokenizer) -> dict[int, str]:
    """Token id -> digits, for every vocabulary token that decodes to a run of 1-3 digits."""
    out = {}
    for token, i in tokenizer.get_vocab().items():
        text = tokenizer.convert_tokens_to_string([token])
        if 1 <= len(text) <= 3 and text.isascii() and text.isdigit():
            out[i] = text
    return dict(sorted(out.items()))


def fourier_number_embeddings(model, tokenizer, scale: float, seed: int = 0) -> int:
    """Give the number tokens' input and output embeddings Fourier features of their value (see above), in place.

    Each such row becomes ``scale`` x (the mean row norm) x its unit feature vector in a seeded random subspace,
    plus 0.3 x its random row (tokens stay apart where features coincide). Returns how many tokens it set.
    """
    ids = number_tokens(tokenizer)
    if not ids:
        return 0
    feats = torch.tensor([_number_features(d) for d in ids.values()])
    feats = feats / feats.norm(dim=1, keepdim=True)
    index = torch.tensor(list(ids))
    with torch.no_grad():
        for weight in (model.get_input_embeddings().weight, model.get_output_embeddings().weight):
            basis, _ = torch.linalg.qr(
                torch.randn(weight.shape[1], feats.shape[1], generator=torch.Generator().manual_seed(seed))
            )
            structured = (feats @ basis.T) * weight.norm(dim=1).mean() * scale
            weight[index] = structured.to(weight.dtype) + 0.3 * weight[index]
    return len(ids)


def held_out(data: str, n: int) -> tuple[list, list]:
    train, val = [], []
    for src in ("nuscenes", "navsim"):
        tr, va = read_split(data, src, "train", "fast"), read_split(data, src, "val", "fast")
        if not va:
            held = set(sorted({s.scene for s in tr})[::5])
            tr, va = [s for s in tr if s.scene not in held], [s for s in tr if s.scene in held]
        random.Random(0).shuffle(va)
        train, val = train + tr, val + va[:n]
    return train, val


def answer(model, proc, samples, max_new: int) -> list[str]:
    tok = proc.tokenizer
    texts = []
    for s in samples:
        conv = messages(s, "fast")
        conv[0]["content"] = [p for p in conv[0]["content"] if p["type"] == "text"]
        texts.append(proc.apply_chat_template(conv, tokenize=False, add_generation_prompt=True))
    tok.padding_side = "left"
    batch = tok(texts, return_tensors="pt", padding=True, add_special_tokens=False)
    with torch.inference_mode():
        out = model.generate(**batch, max_new_tokens=max_new, do_sample=False, pad_token_id=tok.pad_token_id)
    return tok.batch_decode(out[:, batch.input_ids.shape[1] :], skip_special_tokens=True)


def evaluate(model, proc, val, max_new: int, no_history: bool = False) -> dict:
    model.eval()
    res = {}
    benchmarks = [(src, src, val) for src in ("nuscenes", "navsim")]
    if no_history:
        bare = [s.without_history() for s in val]
        benchmarks += [(f"{src}/no_history", src, bare) for src in ("nuscenes", "navsim")]
    for name, src, samples in benchmarks:
        vs = [s for s in samples if s.source == src]
        rows = []
        for i in range(0, len(vs), 8):
            chunk = vs[i : i + 8]
            for s, text in zip(chunk, answer(model, proc, chunk, max_new), strict=True):
                a = parse(text, n_waypoints=HORIZON[s.source])
                cv, gt = np.asarray(constant_velocity(s)), np.asarray(s.future)
                plan = np.asarray([p[:2] for p in a.planning]) if a.ok else cv
                gt_boxes = [o.bbox_2d for o in s.key_objects]
                perc = perception_score([o.bbox_2d for o in a.perception], gt_boxes) if a.ok else 0.0
                l2, cv_l2 = np.linalg.norm(plan - gt, axis=-1).mean(), np.linalg.norm(cv - gt, axis=-1).mean()
                rows.append((a.ok, l2, cv_l2, perc))
        r = np.asarray(rows, dtype=float)
        res[name] = {k: round(float(v), 3) for k, v in zip(("parse", "l2", "cv_l2", "perc"), r.mean(0), strict=True)}
    model.train()
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="models/base")
    ap.add_argument("--data", default="data")
    ap.add_argument("--params", default="params.yaml", help="the command rule of the synthetic motions")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--mix", type=float, default=0.0, help="share of each batch that is synthetic ego motion")
    ap.add_argument("--eval-every", type=int, default=500)
    ap.add_argument("--held-out", type=int, default=40, help="held-out samples per benchmark")
    ap.add_argument("--max-new-tokens", type=int, default=420)
    ap.add_argument("--save", default="")
    ap.add_argument(
        "--decimals", type=int, default=2, help="decimals of every metre figure in prompts and answers (lever study)"
    )
    ap.add_argument(
        "--number-scale", type=float, default=0.0, help="> 0: Fourier number-token embeddings at this scale (lever)"
    )
    ap.add_argument("--seed", type=int, default=0, help="the warm-up's seed (batch order, synthetic motions)")
    ap.add_argument("--history-dropout", type=float, default=0.0, help="sft.history_dropout (the no_history lever)")
    a = ap.parse_args()
    if a.decimals != 2:  # the lever of docs/demo.md: the renderers' default precision, for this process only
        import autodrive_p3.answer as answer_module

        answer_module.round_number.__defaults__ = (a.decimals,)
        answer_module.points_text.__defaults__ = (a.decimals,)
    train, val = held_out(a.data, a.held_out)
    train = with_history_dropout(train, a.history_dropout, seed=a.seed)  # the stage's rule (its seed: common.seed)
    print(f"train {len(train)} held-out {len(val)}", flush=True)
    model, proc = load_policy(a.model)
    if a.number_scale > 0:
        print(f"fourier number embeddings: {fourier_number_embeddings(model, proc.tokenizer, a.number_scale)} tokens")
    cfg = TextWarmupConfig(steps=a.steps, batch_size=a.batch, learning_rate=a.lr, ego_motion_fraction=a.mix)
    losses: list[float] = []
    t0 = time.perf_counter()

    def on_step(step: int, row: dict[str, float]) -> None:  # the stage's own warm-up, evaluated as it goes
        losses.append(row["loss"])
        if step % a.eval_every == 0 or step == a.steps:
            res = evaluate(model, proc, val, a.max_new_tokens, no_history=a.history_dropout > 0)
            print(f"step {step} loss {np.mean(losses[-50:]):.3f} t {time.perf_counter() - t0:.0f}s {res}", flush=True)

    rule = load_params(a.params).build_data.command
    text_warmup(model, proc, train, cfg, "fast", seed=a.seed, on_step=on_step, rule=rule)
    if a.save:
        model.save_pretrained(a.save)
        proc.save_pretrained(a.save)


if __name__ == "__main__":
    main()
