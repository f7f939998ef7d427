"""GPU check (P3-10): generation speed per thinking mode at Qwen2.5-VL-3B's sizes, and tiny bf16 SFT / GRPO steps.

Part 1 builds a Qwen2.5-VL with the 3B's architecture sizes (``benchmarks/configs/qwen2_5_vl_3b.json``) and random
weights, bf16 with SDPA attention, and times the evaluate stage's generation path (``policy.generate.HFBackend``:
the project's prompt builder, processor inputs and ``generate`` call) on nuScenes-shaped samples (6 frames of
448x252, 432 visual tokens) at batch 1 and batch 8, in each mode with a fixed number of new tokens per mode
(:data:`BUDGET`; every row generates exactly that many, as random weights would otherwise stop at random). It
prints seconds per call, Hz (scenes per second) and generated tokens per second.
Part 2 runs a few bf16 steps of the project's SFT and P3-GRPO trainers (``training.sft`` / ``training.grpo``) on the
tiny model of ``params.yaml: model.tiny`` on the same device, when TRL is importable (else: skipped).

Needs only torch and transformers (>= 5.17) plus their usual dependencies (numpy, Pillow, PyYAML, tokenizers, httpx);
the project is imported from ``src/`` (no install), nothing is downloaded. Module-level imports are the standard
library only, so a missing package is reported by :func:`preflight`, not by a traceback.

Run:  bash benchmarks/gpu_check.sh                    (CUDA; about 4-6 min on one H100, bounded at 8 min)
      python benchmarks/gpu_check.py --cpu-smoke      (the same code path on CPU at toy sizes, seconds)
      python benchmarks/gpu_check.py --json out.json  (also write the rows as JSON)
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import os
import sys
import tempfile
import time
import traceback
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "benchmarks" / "configs" / "qwen2_5_vl_3b.json"
MODES = ("fast", "detailed")
# New tokens per answer and mode. Fast: the P3 answer with empty think sections; detailed: the same answer after
# the three think sections. Both are the policy/budget.py budget (longest train answer + 25 %) of the embedded
# default's train split with the template P3-CoT, in a BPE tokenizer with Qwen2's one-digit number split (the
# closest offline stand-in for Qwen's tokenizer): ``python benchmarks/gpu_check.py --derive-budgets data`` printed
# nuScenes fast 182 (median answer 100), detailed 773 (median 388); NAVSIM fast 349, detailed 1337.
BUDGET = {"fast": 182, "detailed": 773}
SMOKE_BUDGET = {"fast": 6, "detailed": 18}
BATCHES = (1, 8)
# The toy sizes of --cpu-smoke: same model class, same code, seconds on a CPU.
SMOKE_SIZES = {
    "text_config": {"hidden_size": 64, "intermediate_size": 128, "num_hidden_layers": 2, "num_attention_heads": 2,
                    "num_key_value_heads": 1, "rope_parameters": {"rope_type": "default", "rope_theta": 1e6,
                                                                   "mrope_section": [4, 6, 6]}},
    "vision_config": {"depth": 2, "hidden_size": 32, "intermediate_size": 64, "num_heads": 2,
                      "fullatt_block_indexes": [1], "out_hidden_size": 64},
}  # fmt: skip
REQUIRED = ("torch", "transformers", "numpy", "PIL", "yaml", "tokenizers", "httpx")
MIN_TRANSFORMERS = (5, 17)


@dataclasses.dataclass
class Row:
    part: str
    mode: str = "-"
    batch: int = 0
    new_tokens: int = 0  # generated tokens per call (all rows of the batch)
    seconds: float = float("nan")  # per call (generation) or per optimiser step (training)
    hz: float = float("nan")  # scenes per second
    tokens_per_s: float = float("nan")
    status: str = "ok"
    note: str = ""


def preflight() -> list[str]:
    """The problems that stop the check: missing packages, an old transformers."""
    problems = [f"missing python package: {m}" for m in REQUIRED if importlib.util.find_spec(m) is None]
    if not problems:
        import transformers

        version = tuple(int(p) for p in transformers.__version__.split(".")[:2] if p.isdigit())
        if version < MIN_TRANSFORMERS:
            problems.append(f"transformers {transformers.__version__} < {'.'.join(map(str, MIN_TRANSFORMERS))}")
    return problems


def synthetic_samples(root: Path, n: int, source: str = "nuscenes", seed: int = 0) -> list:
    """``n`` label-consistent samples of ``source`` with random JPEG frames under ``root`` (think sections filled)."""
    import numpy as np
    from PIL import Image

    from autodrive_p3.types import HISTORY, HORIZON, KeyObject, Sample

    size, n_frames = {"nuscenes": ((448, 252), 6), "navsim": ((672, 168), 4)}[source]
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        frames = []
        for k in range(n_frames):
            rel = f"frames/{source}-{i}_{k}.jpg"
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            Image.fromarray(rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)).save(root / rel, quality=80)
            frames.append(rel)
        speed = float(rng.uniform(2, 12))
        objs = tuple(
            KeyObject(label, (40.0 + 60 * j, 100.0, 90.0 + 60 * j, 140.0), "straight", 10.0 + 5 * j)
            for j, label in enumerate(("car", "pedestrian", "truck")[: 1 + i % 3])
        )
        out.append(
            Sample(
                sample_id=f"{source}-{i}",
                source=source,
                split="train",
                scene=f"scene-{i}",
                frames=tuple(frames),
                image_size=size,
                speed=speed,
                history=tuple((0.0, round(-speed * 0.5 * (HISTORY[source] - t), 2)) for t in range(HISTORY[source])),
                command="straight",
                future=tuple((0.0, round(speed * 0.5 * (t + 1), 2)) for t in range(HORIZON[source])),
                key_objects=objs,
                ego_status=(speed, 0.0, 0.1, 0.0) if source == "navsim" else (),
                future_heading=(0.0,) * HORIZON[source] if source == "navsim" else (),
                think_perception="A car is ahead in the ego lane; a pedestrian waits on the right sidewalk.",
                think_prediction="The car keeps its lane at a steady speed; the pedestrian stays on the sidewalk.",
                think_planning="The lane ahead is clear, so keep the lane and hold the current speed.",
                metric_ref=f"ref-{i}",
            )
        )
    return out


def corpus(samples: list) -> list[str]:
    from autodrive_p3.answer import target_text
    from autodrive_p3.data.prompts import prompt_text

    return [prompt_text(s, m) + target_text(s, m) for s in samples for m in MODES]


def model_config(sizes: dict, tokenizer):
    """``Qwen2_5_VLConfig`` of ``sizes`` (text / vision sections) with ``tokenizer``'s special token ids."""
    from transformers import Qwen2_5_VLConfig

    ids = tokenizer.convert_tokens_to_ids
    text = {
        **sizes["text_config"],
        "bos_token_id": None,
        "eos_token_id": tokenizer.eos_token_id,
        "pad_token_id": tokenizer.pad_token_id,
    }
    text.setdefault("vocab_size", len(tokenizer))
    if text["vocab_size"] < len(tokenizer):
        raise ValueError(f"{CONFIG}: text_config.vocab_size {text['vocab_size']} < tokenizer size {len(tokenizer)}")
    return Qwen2_5_VLConfig(
        text_config=text,
        vision_config=sizes["vision_config"],
        image_token_id=ids("<|image_pad|>"),
        video_token_id=ids("<|video_pad|>"),
        vision_start_token_id=ids("<|vision_start|>"),
        vision_end_token_id=ids("<|vision_end|>"),
        tie_word_embeddings=sizes.get("tie_word_embeddings", False),
    )


def load_sizes(smoke: bool) -> dict:
    raw = json.loads(CONFIG.read_text())
    for key in ("text_config", "vision_config"):
        if key not in raw:
            raise ValueError(f"{CONFIG}: {key} missing")
    if smoke:
        raw = {"text_config": dict(SMOKE_SIZES["text_config"]), "vision_config": dict(SMOKE_SIZES["vision_config"])}
    return raw


def generation_rows(device: str, smoke: bool, root: Path, deadline: float, repeats: int) -> list[Row]:
    import torch
    from transformers import AutoModelForImageTextToText

    from autodrive_p3.config import GenerationConfig
    from autodrive_p3.policy.generate import HFBackend
    from autodrive_p3.policy.tiny import build_processor, train_tokenizer

    budget = SMOKE_BUDGET if smoke else BUDGET
    samples = synthetic_samples(root, max(BATCHES))
    tokenizer = train_tokenizer(corpus(samples), vocab_size=4096, min_frequency=2, digits_per_token=1)
    processor = build_processor(tokenizer, 448 * 252)
    sizes = load_sizes(smoke)
    dtype = torch.bfloat16  # on CPU too (--cpu-smoke): the dtype path the GPU run takes
    t0 = time.perf_counter()
    torch.manual_seed(0)
    with torch.device(device):
        model = AutoModelForImageTextToText.from_config(
            model_config(sizes, tokenizer), dtype=dtype, attn_implementation="sdpa"
        )
    model.eval()
    params_b = sum(p.numel() for p in model.parameters()) / 1e9
    rows = [Row("build", note=f"{params_b:.2f} B params, {dtype}, sdpa, {time.perf_counter() - t0:.1f} s")]
    gen = model.generation_config
    gen.eos_token_id, gen.bos_token_id, gen.pad_token_id = tokenizer.eos_token_id, None, tokenizer.pad_token_id
    for batch in BATCHES:
        cfg = GenerationConfig("hf", 4, 0.0, 1.0, batch, 1, "", "-", 1.0)
        gen.min_new_tokens = 4
        HFBackend(model, processor, cfg, root).generate(samples[:batch], "fast")  # warm-up (kernels, allocator)
        for mode in MODES:
            n = budget[mode]
            if time.perf_counter() > deadline:
                rows.append(Row("generate", mode, batch, status="skipped", note="time budget spent"))
                continue
            gen.min_new_tokens = n  # exactly n new tokens per row: random weights would stop at random
            backend = HFBackend(model, processor, dataclasses.replace(cfg, max_new_tokens=n), root)
            times, tokens = [], 0
            for _ in range(repeats):
                if times and time.perf_counter() > deadline:  # one call measured: enough when time runs out
                    break
                if device == "cuda":
                    torch.cuda.synchronize()
                t1 = time.perf_counter()
                out = backend.generate(samples[:batch], mode)
                if device == "cuda":
                    torch.cuda.synchronize()
                times.append(time.perf_counter() - t1)
                tokens = sum(g.new_tokens for g in out)
            s = sum(times) / len(times)
            rows.append(Row("generate", mode, batch, tokens, s, batch / s, tokens / s, note=f"{len(times)} call(s)"))
    del model
    if device == "cuda":
        torch.cuda.empty_cache()
    return rows


def _tiny(root: Path, samples: list):
    from autodrive_p3.config import load_params
    from autodrive_p3.policy.tiny import save_tiny

    params = load_params(REPO / "params.yaml")
    return params, save_tiny(root / "tiny", corpus(samples), params.model.tiny, params.common.seed)


def sft_rows(device: str, smoke: bool, root: Path, steps: int) -> list[Row]:
    import torch

    from autodrive_p3.policy.model import load_policy
    from autodrive_p3.training.sft import build_trainer

    samples = synthetic_samples(root, 8)
    params, folder = _tiny(root, samples)
    model, processor = load_policy(folder)
    model.to(device).train()
    trainer_cfg = {
        **params.sft.trainer,
        "max_steps": steps,
        "save_strategy": "no",
        "bf16": device == "cuda",
        "dataloader_pin_memory": device == "cuda",
        "use_cpu": device == "cpu",
    }
    trainer = build_trainer(model, processor, samples, trainer_cfg, root / "sft-out", "fast", 0, root=root)
    t0 = time.perf_counter()
    trainer.train()
    if device == "cuda":
        torch.cuda.synchronize()
    s = (time.perf_counter() - t0) / steps
    bs = trainer.args.per_device_train_batch_size
    losses = [h["loss"] for h in trainer.state.log_history if "loss" in h]
    note = f"{steps} steps, loss {losses[0]:.2f} -> {losses[-1]:.2f}" if losses else f"{steps} steps"
    return [Row("sft-tiny", "fast", bs, seconds=s, hz=bs / s, note=note + (", bf16" if device == "cuda" else ""))]


def grpo_rows_timed(device: str, smoke: bool, root: Path, steps: int) -> list[Row]:
    import torch
    from datasets import Dataset

    from autodrive_p3.training.grpo import build_grpo_trainer, grpo_rows, params_rewards

    samples = synthetic_samples(root, 4)
    params, folder = _tiny(root, samples)
    group = 2 if smoke else params.grpo.trainer["num_generations"]
    trainer_cfg = {
        **params.grpo.trainer,
        "max_steps": steps,
        "num_generations": group,
        "per_device_train_batch_size": group,
        "save_strategy": "no",
        "eval_strategy": "no",
        "bf16": device == "cuda",
        "dataloader_pin_memory": device == "cuda",
        "use_cpu": device == "cpu",
        "max_completion_length": 16 if smoke else 0,
    }
    grpo = dataclasses.replace(params.grpo, trainer=trainer_cfg, measure_kl=False)
    params = dataclasses.replace(params, grpo=grpo)
    funcs, weights = params_rewards(params)
    trainer = build_grpo_trainer(
        params, "p3", folder, Dataset.from_list(grpo_rows(samples, "fast", root=root)), root / "grpo-out",
        funcs, weights, frames_root=root, budget_samples=samples,
    )  # fmt: skip
    t0 = time.perf_counter()
    trainer.train()
    if device == "cuda":
        torch.cuda.synchronize()
    s = (time.perf_counter() - t0) / steps
    note = f"{steps} steps, 1 prompt x group {group}, {trainer.args.max_completion_length} new tokens max"
    note += ", bf16" if device == "cuda" else ""
    return [Row("grpo-tiny", "fast", group, seconds=s, hz=group / s, note=note)]


def derive_budgets(data_dir: Path) -> dict[str, dict[str, int]]:
    """:data:`BUDGET`'s derivation: per benchmark and mode, the budget of the train split with the template P3-CoT."""
    from autodrive_p3.answer import target_text
    from autodrive_p3.config import load_params
    from autodrive_p3.data.cot import CotChecks, TemplateTeacher, synthesize
    from autodrive_p3.data.store import read_samples
    from autodrive_p3.policy.budget import sample_budget
    from autodrive_p3.policy.tiny import train_tokenizer

    cot = load_params(REPO / "params.yaml").cot
    out = {}
    for source in ("nuscenes", "navsim"):
        train = [s for s in read_samples(data_dir / "p3" / source / "samples.parquet") if s.split == "train"]
        kept = synthesize(train, TemplateTeacher(), CotChecks(cot.iou_threshold, cot.trajectory_tol_m, 3)).kept
        tok = train_tokenizer(corpus(kept), 2048, 2, digits_per_token=1)
        out[source] = {"samples": len(kept)}
        for mode in MODES:
            lengths = sorted(len(tok(target_text(s, mode)).input_ids) for s in kept)
            out[source][f"{mode}_median"] = lengths[len(lengths) // 2]
            out[source][f"{mode}_budget"] = sample_budget(tok, kept, mode)
    return out


def table(rows: list[Row], header: str) -> str:
    cols = ("part", "mode", "batch", "new_tokens", "s/call", "Hz", "tokens/s", "status", "note")

    def cell(v) -> str:
        if isinstance(v, float):
            return "-" if v != v else f"{v:.3f}" if v < 10 else f"{v:.1f}"
        return str(v) if v else "-"

    body = [
        [cell(r.part), cell(r.mode), cell(r.batch), cell(r.new_tokens), cell(r.seconds), cell(r.hz),
         cell(r.tokens_per_s), r.status, r.note]
        for r in rows
    ]  # fmt: skip
    widths = [max(len(c), *(len(b[i]) for b in body)) for i, c in enumerate(cols)]
    line = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()  # noqa: E731
    return "\n".join([header, line(cols), line(["-" * w for w in widths]), *map(line, body)])


def goals(rows: list[Row]) -> list[str]:
    """The issue's goals at batch 1: fast >= 2x detailed Hz; on one H100 at the 3B size >= 2 Hz detailed, >= 5 fast."""
    hz = {(r.mode, r.batch): r.hz for r in rows if r.part == "generate" and r.status == "ok"}
    out = []
    for b in BATCHES:
        if ("fast", b) in hz and ("detailed", b) in hz:
            out.append(f"batch {b}: fast / detailed Hz = {hz['fast', b] / hz['detailed', b]:.2f} (goal >= 2)")
    if ("fast", 1) in hz and ("detailed", 1) in hz:
        d, f = hz["detailed", 1], hz["fast", 1]
        out.append(f"batch 1: detailed {d:.2f} Hz (goal >= 2 on one H100), fast {f:.2f} Hz (goal >= 5)")
    return out


def run_part(fn, name: str, *args) -> list[Row]:
    try:
        return fn(*args)
    except ModuleNotFoundError as e:
        return [Row(name, status="skipped", note=f"{e.name} not importable")]
    except Exception as e:  # a part that fails is reported in the table; the other parts still run
        traceback.print_exc()
        return [Row(name, status="failed", note=f"{type(e).__name__}: {str(e).splitlines()[0][:120]}")]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cpu-smoke", action="store_true", help="toy sizes on CPU: the same code path in seconds")
    ap.add_argument("--repeats", type=int, default=2, help="timed generate calls per mode and batch size")
    ap.add_argument("--train-steps", type=int, default=3, help="SFT and GRPO optimiser steps of the tiny model")
    ap.add_argument("--budget-s", type=float, default=330.0, help="rows not started by then are skipped (s)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows here")
    ap.add_argument("--derive-budgets", type=Path, default=None, metavar="DATA_DIR", help="print BUDGET's derivation")
    a = ap.parse_args(argv)
    problems = preflight()
    if problems:
        print("gpu_check: cannot run:\n  " + "\n  ".join(problems), file=sys.stderr)
        return 2
    sys.path.insert(0, str(REPO / "src"))
    if a.derive_budgets:
        print(json.dumps(derive_budgets(a.derive_budgets), indent=1))
        return 0
    import torch
    import transformers

    if not a.cpu_smoke and not torch.cuda.is_available():
        print("gpu_check: no CUDA device (use --cpu-smoke for the CPU code-path check)", file=sys.stderr)
        return 2
    device = "cpu" if a.cpu_smoke else "cuda"
    if not a.cpu_smoke and not all(BUDGET.values()):
        print("gpu_check: BUDGET is not set", file=sys.stderr)
        return 2
    start = time.perf_counter()
    name = torch.cuda.get_device_name(0) if device == "cuda" else "CPU (smoke sizes)"
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        rows = run_part(generation_rows, "generate", device, a.cpu_smoke, root, start + a.budget_s, a.repeats)
        trl = importlib.util.find_spec("trl") is not None
        for fn, part in ((sft_rows, "sft-tiny"), (grpo_rows_timed, "grpo-tiny")):
            if not trl:
                rows.append(Row(part, status="skipped", note="trl not importable (carry its wheel: gpu_check.sh)"))
            elif time.perf_counter() > start + a.budget_s:
                rows.append(Row(part, status="skipped", note="time budget spent"))
            else:
                rows += run_part(fn, part, device, a.cpu_smoke, root / part, a.train_steps)
    header = (
        f"P3-10 GPU check on {name}: torch {torch.__version__}, transformers {transformers.__version__}, "
        f"{time.perf_counter() - start:.0f} s"
    )
    print("\n" + table(rows, header))
    for g in goals(rows):
        print(g)
    if a.json:
        a.json.write_text(json.dumps({"device": name, "rows": [dataclasses.asdict(r) for r in rows]}, indent=1))
    return 1 if any(r.status == "failed" for r in rows) else 0


if __name__ == "__main__":
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
    sys.exit(main())
