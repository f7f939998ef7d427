"""The one model-folder publisher of every training stage: a trained model becomes an ordinary policy folder.

``save_model`` runs on every rank (under DeepSpeed ZeRO-3 it gathers the sharded weights collectively, so a
rank-0-only call would hang), into a temporary sibling folder; rank 0 adds the processor, tokenizer and generation
config, removes anything that is not a safetensors weight file or a plain config / tokenizer file (the Trainer's
``training_args.bin`` is a pickle: model folders never hold one, DESIGN.md's safe-loading rule), then swaps the
folder in with one rename, so ``out_dir`` appears whole or not at all.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path

from autodrive_p3.policy.trained_mode import write_trained_mode

# What a policy folder may hold: weights (safetensors only) and text configs (JSON, the chat template, BPE merges).
ALLOWED_SUFFIXES = (".safetensors", ".json", ".jinja", ".txt")


def publish_model(trainer, processor, out_dir: str | Path, modes: Sequence[str] = (), mode_key: str = "") -> Path:
    """Save ``trainer.model`` + ``processor`` as the policy folder ``out_dir``; returns ``out_dir``.

    ``modes`` (chosen by params key ``mode_key``): the thinking modes it was trained in, recorded in the folder
    (``policy.trained_mode``) so that the stages reading it can refuse a mismatched mode.
    """
    out = Path(out_dir)
    tmp = out.with_name(f".{out.name}.tmp")
    main = trainer.is_world_process_zero()
    if main:
        shutil.rmtree(tmp, ignore_errors=True)
    trainer.accelerator.wait_for_everyone()
    trainer.save_model(str(tmp))  # every rank: ZeRO-3 gathers; the Trainer writes from the main process only
    if main:
        processor.save_pretrained(str(tmp))
        trainer.model.generation_config.save_pretrained(str(tmp))
        for f in tmp.iterdir():
            if f.is_dir():
                shutil.rmtree(f)
            elif not f.name.endswith(ALLOWED_SUFFIXES):
                f.unlink()  # training_args.bin and any other pickle
        if modes:
            write_trained_mode(tmp, modes, mode_key)
        shutil.rmtree(out, ignore_errors=True)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp.rename(out)
    trainer.accelerator.wait_for_everyone()
    return out


def publish_skip(out: Path, ckpt: Path, report: Path, record: dict, curve_header: str) -> dict[str, float]:
    """A training stage switched off by its params: ``out`` holds only ``skipped.json`` (``record``, with its
    ``reason``; the DVC output exists, no model does: evaluate refuses it by name), the checkpoint folder exists
    (a declared DVC output; empty on a fresh clone, else left as it is), the curve is its header, the metrics say
    ``skipped``."""
    import json
    import shutil

    from autodrive_p3.atomic import write_text
    from autodrive_p3.tracking import write_metrics

    ckpt.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    (tmp / "skipped.json").write_text(json.dumps(record) + "\n")
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    report.mkdir(parents=True, exist_ok=True)
    write_text(report / "curve.csv", curve_header + "\n")
    metrics = {"skipped": 1.0}
    write_metrics(report / "metrics.json", metrics)
    print(record["reason"], flush=True)
    return metrics
