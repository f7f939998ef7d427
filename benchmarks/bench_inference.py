"""Inference speed per thinking mode: the hf backend in process and the openai backend over HTTP, same policy.

For each mode (fast: answers only; detailed: the three think sections too) and backend, the policy answers the same
prompts with the evaluate stage's generation code (``policy.generate``), greedy, at the mode's token budget
(``policy.budget``: longest train answer in the policy's tokenizer + 25 %). Prints per backend and mode: samples,
latency mean / p90 (per sample: hf = the batch's time / its size, openai = the request's round trip), generated
tokens per answer and Hz (answers per second of wall time) and tokens/s.

* ``openai`` posts through ``OpenAIBackend`` (``ChatClient``: HTTP, the JPEG-sequence video URL, concurrency) to a
  real HTTP server on 127.0.0.1 (``loopback_openai.LoopbackServer``) that answers with the same model in process,
  one request at a time: the request path's overhead, not vLLM's throughput (``infra/vllm`` serves the real one).
* The policy: ``--model DIR`` (a trained folder, e.g. ``models/sft``; it stops at its own end of answer), or by
  default the tiny model of ``params.yaml: model.tiny`` with random weights, built here; random weights would stop
  at random, so that one generates exactly the budget (``min_new_tokens``) and the rows measure the cost of each
  mode's answer length.
* The prompts: ``--data DIR`` (test split of ``DIR/p3/nuscenes/samples.parquet``) or by default nuScenes-shaped
  synthetic samples (``gpu_check.synthetic_samples``); the budgets come from the train split with its P3-CoT
  (``cot.parquet``, or the template teacher's when there is none).

Run:  python benchmarks/bench_inference.py [--model models/sft --data data] [--samples 8] [--batch 8]
      [--concurrency 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))  # gpu_check, loopback_openai

from gpu_check import corpus, synthetic_samples  # noqa: E402
from loopback_openai import LoopbackServer  # noqa: E402

from autodrive_p3.answer import MODES  # noqa: E402
from autodrive_p3.config import GenerationConfig, load_params  # noqa: E402
from autodrive_p3.policy.budget import sample_budget  # noqa: E402
from autodrive_p3.policy.generate import HFBackend, OpenAIBackend  # noqa: E402
from autodrive_p3.policy.model import load_policy  # noqa: E402


def p90(xs: list[float]) -> float:
    """The 90th percentile, nearest rank."""
    xs = sorted(xs)
    return xs[max(0, math.ceil(0.9 * len(xs)) - 1)]


def stats(backend: str, mode: str, gens: list, wall: float) -> dict:
    lat = [g.latency_s for g in gens]
    tokens = [g.new_tokens for g in gens]
    return {
        "backend": backend,
        "mode": mode,
        "samples": len(gens),
        "latency_mean_s": sum(lat) / len(lat),
        "latency_p90_s": p90(lat),
        "new_tokens_mean": sum(tokens) / len(tokens),
        "hz": len(gens) / wall,
        "tokens_per_s": sum(tokens) / wall,
    }


def with_cot(train: list) -> list:
    """The train samples with think sections: the template P3-CoT (the cot stage's offline teacher), verified."""
    from autodrive_p3.data.cot import CotChecks, TemplateTeacher, synthesize

    cot = load_params(REPO / "params.yaml").cot
    return synthesize(train, TemplateTeacher(), CotChecks(cot.iou_threshold, cot.trajectory_tol_m, 3)).kept


def prompt_samples(data: Path | None, root: Path, n: int) -> tuple[list, list, Path]:
    """(test prompts, train samples with CoT, frames root): ``data``'s nuScenes splits, or synthetic ones."""
    if data is None:
        samples = synthetic_samples(root, max(n, 16))
        return samples[:n], with_cot(samples), root
    from autodrive_p3.data.sources import read_split, samples_file

    train = (
        read_split(data, "nuscenes", "train", "detailed")
        if samples_file(data, "nuscenes", "detailed").is_file()
        else with_cot(read_split(data, "nuscenes", "train", "fast"))
    )
    test = read_split(data, "nuscenes", "test", "fast", n)
    # frame paths are relative to the repository the data belongs to (data/p3/...): "." or the data dir's parent
    frames_root = next((r for r in (Path("."), data.resolve().parent) if (r / test[0].frames[0]).is_file()), Path("."))
    return test, train, frames_root


def run(model_dir: Path | None, data: Path | None, n: int, batch: int, concurrency: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        samples, train, frames_root = prompt_samples(data, root / "prompts", n)
        forced = model_dir is None
        if forced:  # the base_model stage's tiny model, trained tokenizer on these prompts and answers
            from autodrive_p3.policy.tiny import save_tiny

            params = load_params(REPO / "params.yaml")
            model_dir = save_tiny(root / "tiny", corpus(train), params.model.tiny, params.common.seed)
        model, processor = load_policy(model_dir)
        budgets = {m: sample_budget(processor.tokenizer, train, m) for m in MODES}
        cfg = GenerationConfig("hf", 1, 0.0, 1.0, batch, concurrency, "", "p3-policy", 300.0, api_key_env="")
        rows = []
        HFBackend(model, processor, dataclasses.replace(cfg, max_new_tokens=4), frames_root).generate(
            samples[:1], "fast"
        )
        with LoopbackServer(model, processor) as server:
            for mode in MODES:
                mcfg = dataclasses.replace(cfg, max_new_tokens=budgets[mode])
                if forced:
                    model.generation_config.min_new_tokens = budgets[mode]
                backends = {
                    "hf": HFBackend(model, processor, mcfg, frames_root),
                    "openai": OpenAIBackend(
                        dataclasses.replace(mcfg, backend="openai", base_url=server.url), frames_root
                    ),
                }
                for name, backend in backends.items():
                    t0 = time.perf_counter()
                    gens = backend.generate(samples, mode)
                    rows.append({**stats(name, mode, gens, time.perf_counter() - t0), "budget": budgets[mode]})
        return {
            "model": "tiny, random weights (exactly the budget)" if forced else str(model_dir),
            "prompts": "synthetic nuScenes-shaped" if data is None else f"{data}/p3/nuscenes test",
            "batch": batch,
            "concurrency": concurrency,
            "torch_threads": torch.get_num_threads(),
            "rows": rows,
        }


def table(result: dict) -> str:
    cols = ["backend", "mode", "samples", "budget", "latency_mean_s", "latency_p90_s", "new_tokens_mean", "hz",
            "tokens_per_s"]  # fmt: skip
    cells = [[f"{r[c]:.3f}" if isinstance(r[c], float) else str(r[c]) for c in cols] for r in result["rows"]]
    widths = [max(len(c), *(len(x[i]) for x in cells)) for i, c in enumerate(cols)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in [cols, *cells]]
    head = (
        f"policy: {result['model']}; prompts: {result['prompts']}; hf batch {result['batch']}, "
        f"openai concurrency {result['concurrency']}, {result['torch_threads']} torch thread(s)"
    )
    hz = {(r["backend"], r["mode"]): r["hz"] for r in result["rows"]}
    ratios = [f"{b}: fast / detailed Hz = {hz[b, 'fast'] / hz[b, 'detailed']:.2f}" for b in ("hf", "openai")]
    return "\n".join([head, *lines, *ratios])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, default=None, help="a policy folder (default: the tiny model, random)")
    ap.add_argument("--data", type=Path, default=None, help="data dir with p3/nuscenes (default: synthetic)")
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--batch", type=int, default=8, help="hf: prompts per generate call")
    ap.add_argument("--concurrency", type=int, default=2, help="openai: requests in flight")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    result = run(a.model, a.data, a.samples, a.batch, a.concurrency)
    print(table(result))
    if a.json:
        a.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
