"""base_model: the base VLM folder ``models/base`` that SFT starts from.

Embedded default (``model.base: tiny``): train a byte-level BPE tokenizer on the training prompts and target
answers (both thinking modes) of ``sft.sources``, build a tiny random Qwen2.5-VL sized by ``model.tiny`` and seeded
by ``common.seed``, and save it as an HF folder. Paper scale (``model.base: /path/to/Qwen2.5-VL-3B-Instruct``):
check that local folder and link its files into ``models/base`` (used as is, nothing downloaded, nothing copied).

Reads:  ${common.data_dir}/p3/<source>/samples.parquet (train split; tiny only)
Writes: ${common.models_dir}/base/, reports/base_model/metrics.json
Run:    python -m stages.base_model
"""

from __future__ import annotations

import math
import os
import shutil
import time
from pathlib import Path

from safetensors import safe_open

from autodrive_p3.answer import MODES, target_text
from autodrive_p3.config import Params, load_params, to_dict
from autodrive_p3.data.prompts import prompt_text
from autodrive_p3.data.sources import read_split
from autodrive_p3.policy.model import check_model_folder, link_model_folder
from autodrive_p3.policy.tiny import save_tiny
from autodrive_p3.tracking import start_run, write_metrics


def corpus(params: Params) -> list[str]:
    """Training prompts and targets in both modes, each its own text (in a conversation special tokens part them)."""
    texts = []
    for source in params.sft.sources:
        for s in read_split(params.common.data_dir, source, "train", "fast"):
            texts += [t for m in MODES for t in (prompt_text(s, m), target_text(s, m))]
    if not texts:
        raise ValueError(f"no train samples in {params.common.data_dir}/p3/{{{','.join(params.sft.sources)}}}")
    return texts


def main(params: Params) -> dict[str, float]:
    t0 = time.perf_counter()
    out = Path(params.common.models_dir) / "base"
    # Build next to the target and swap in at the end: a failed run leaves the previous folder intact.
    tmp = out.with_name(f".base.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    metrics: dict[str, float] = {}
    if params.model.base == "tiny":
        texts = corpus(params)
        save_tiny(tmp, texts, params.model.tiny, params.common.seed)
        metrics["corpus_texts"] = float(len(texts))
    else:
        check_model_folder(params.model.base)
        link_model_folder(params.model.base, tmp)
    info = check_model_folder(tmp)
    metrics.update({k: float(v) for k, v in info.items()})
    if params.model.base == "tiny":
        with safe_open(tmp / "model.safetensors", "pt") as f:
            metrics["parameters"] = float(sum(math.prod(f.get_slice(k).get_shape()) for k in f.keys()))  # noqa: SIM118
    shutil.rmtree(out, ignore_errors=True)
    os.replace(tmp, out)
    metrics["seconds"] = time.perf_counter() - t0

    report = Path(params.common.reports_dir) / "base_model" / "metrics.json"
    report.parent.mkdir(parents=True, exist_ok=True)
    write_metrics(report, metrics)
    with start_run(
        params.tracking, "base_model", {"model": to_dict(params.model), "common": to_dict(params.common)}
    ) as t:
        t.log_metrics(metrics)
    return metrics


if __name__ == "__main__":
    main(load_params())
