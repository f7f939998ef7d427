"""Training speed of the settings in params.yaml (or a profile): SFT samples/s and a GRPO step split into parts.

Needs the stage outputs it trains from (``dvc repro sft`` or a demo run: data/p3, models/base, models/sft).
Prints, for the current params (apply a profile first, e.g. ``dvc exp run $(autodrive-p3 profile
infra/profiles/demo.yaml)`` then run this in that workspace, or pass ``--profile``):

* SFT: video samples per second of a full training step (collate + forward + backward + optimiser), and the text
  warm-up's samples per second;
* GRPO: seconds per optimiser step and their split into rollout (generation), reward (every reward function)
  and loss (log-prob forwards of policy / reference, backward, optimiser), for ``grpo.max_train_samples``-style
  prompts x ``num_generations``. Goal (P3-09) on 2 cores: 8 prompts x group 8 in at most 10 s.

Run:  python benchmarks/bench_train.py [--profile infra/profiles/demo.yaml] [--steps 2] [--threads N] [--unshared]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import torch

from autodrive_p3.config import Params, from_dict, load_params, read_yaml
from autodrive_p3.data.sources import read_split


def with_profile(params_path: Path, profile: Path | None) -> Params:
    if profile is None:
        return load_params(params_path)
    from autodrive_p3.profiles import load_profile, merge

    base = read_yaml(params_path.read_text())
    return from_dict(Params, merge(base, load_profile(profile, params_path)), str(profile))


def bench_sft(params: Params, batches: int) -> dict[str, float]:
    from autodrive_p3.policy.model import load_policy
    from autodrive_p3.training.sft import P3Collator, text_example

    cfg, data = params.sft, params.common.data_dir
    samples = [s for src in cfg.sources for s in read_split(data, src, "train", cfg.mode)]
    model, processor = load_policy(Path(params.common.models_dir) / "base")
    model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    bs = cfg.trainer.get("per_device_train_batch_size", 8)
    collator = P3Collator(processor, cfg.mode)
    # one benchmark per batch is the common case; mixing sources only changes padding
    chunks = [samples[i * bs : (i + 1) * bs] for i in range(batches + 1)]
    t_collate = t_step = 0.0
    for k, chunk in enumerate(chunks):
        t0 = time.perf_counter()
        batch = collator(chunk)
        t1 = time.perf_counter()
        model(**batch).loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)
        if k:  # the first step warms up allocators
            t_collate += t1 - t0
            t_step += time.perf_counter() - t1
    n = batches * bs
    ex = [text_example(processor, s, cfg.mode) for s in samples[: 8 * 4]]
    pad = processor.tokenizer.pad_token_id
    t0 = time.perf_counter()
    for i in range(4):
        part = ex[8 * i : 8 * i + 8]
        w = max(len(a) for a, _ in part)
        ids = torch.tensor([a + [pad] * (w - len(a)) for a, _ in part])
        labels = torch.tensor([b + [-100] * (w - len(b)) for _, b in part])
        model(input_ids=ids, labels=labels).loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)
    text_s = time.perf_counter() - t0
    return {
        "sft/samples_per_s": n / (t_collate + t_step),
        "sft/collate_share": t_collate / (t_collate + t_step),
        "warmup/samples_per_s": 32 / text_s,
    }


class Timed:
    """A reward function that adds its wall time to a shared counter (same name, same scores)."""

    def __init__(self, f, clock: dict) -> None:
        self.f, self.clock, self.__name__ = f, clock, f.__name__

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return self.f(*args, **kwargs)
        finally:
            self.clock["reward"] += time.perf_counter() - t0


def bench_grpo(params: Params, steps: int, prompts: int) -> dict[str, float]:
    from datasets import Dataset

    from autodrive_p3.training.grpo import build_grpo_trainer, grpo_rows, params_rewards

    cfg = params.grpo
    mode = params.sft.mode if cfg.mode == "auto" else cfg.mode  # auto: the SFT model's mode
    group = cfg.trainer["num_generations"]
    samples = [s for src in cfg.sources for s in read_split(params.common.data_dir, src, "train", mode)]
    rows = grpo_rows(samples[: prompts * (steps + 1)], mode)
    clock = {"reward": 0.0, "generate": 0.0}
    funcs, weights = params_rewards(params)
    trainer_cfg = {
        **cfg.trainer,
        "max_steps": steps,
        "per_device_train_batch_size": prompts * group,
        "gradient_accumulation_steps": 1,
        "save_strategy": "no",
        "eval_strategy": "no",
    }
    timed = dataclasses.replace(params, grpo=dataclasses.replace(cfg, trainer=trainer_cfg))
    with tempfile.TemporaryDirectory() as out:
        trainer = build_grpo_trainer(
            timed,
            "p3",
            Path(params.common.models_dir) / "sft",
            Dataset.from_list(rows),
            out,
            [Timed(f, clock) for f in funcs],
            weights,
        )
        inner = trainer._generate_and_score_completions

        def gen(inputs):
            t0 = time.perf_counter()
            try:
                return inner(inputs)
            finally:
                clock["generate"] += time.perf_counter() - t0

        trainer._generate_and_score_completions = gen
        t0 = time.perf_counter()
        trainer.train()
        total = time.perf_counter() - t0
    # _generate_and_score_completions holds the rollout, the rewards and the old / reference log-probs
    rollout = clock["generate"] - clock["reward"]
    return {
        "grpo/prompts": float(prompts),
        "grpo/group": float(group),
        "grpo/s_per_step": total / steps,
        "grpo/rollout_s_per_step": rollout / steps,
        "grpo/reward_s_per_step": clock["reward"] / steps,
        "grpo/loss_s_per_step": (total - clock["generate"]) / steps,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--profile", type=Path, default=None)
    ap.add_argument("--steps", type=int, default=2)
    ap.add_argument("--prompts", type=int, default=8)
    ap.add_argument("--sft-batches", type=int, default=4)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: leave torch's default)")
    ap.add_argument(
        "--unshared", action="store_true",
        help="also time the GRPO step with every copy of a group's clip encoded (policy/shared_clips.py patched "
        "out): prints both and their ratio",
    )  # fmt: skip
    a = ap.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    params = with_profile(a.params, a.profile)
    out = {"torch_threads": float(torch.get_num_threads())}
    out.update(bench_sft(params, a.sft_batches))
    if a.unshared:
        import autodrive_p3.training.grpo as grpo

        shipped, grpo.share_repeated_clips = grpo.share_repeated_clips, lambda model: model
        try:
            unshared = bench_grpo(params, a.steps, a.prompts)
        finally:
            grpo.share_repeated_clips = shipped
        out.update({k.replace("grpo/", "grpo_unshared/"): v for k, v in unshared.items() if k.endswith("s_per_step")})
    out.update(bench_grpo(params, a.steps, a.prompts))
    print(json.dumps({k: round(v, 3) for k, v in out.items()}, indent=1))
    if a.unshared:
        ratio = out["grpo_unshared/s_per_step"] / out["grpo/s_per_step"]
        print(f"GRPO step, every clip copy encoded / each clip once: {ratio:.2f}x")
    print(
        f"GRPO step ({a.prompts} prompts x group {int(out['grpo/group'])}): "
        f"{out['grpo/s_per_step']:.1f} s (goal <= 10 s)"
    )


if __name__ == "__main__":
    main()
