"""Load and check a policy model folder (the tiny model or a local Qwen2.5-VL checkpoint).

A policy folder is an ordinary Hugging Face folder: ``config.json`` (``model_type: qwen2_5_vl``), safetensors
weights, the processor and tokenizer files and a chat template. It is loaded with ``AutoProcessor`` /
``AutoModelForImageTextToText`` and ``trust_remote_code=False``; pickled ``*.bin`` weights are refused (safetensors
only), so loading a folder never runs code from it.

Example:
    >>> import json, tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "config.json").write_text(json.dumps({"model_type": "llava"}))
    >>> check_model_folder(d)
    Traceback (most recent call last):
    ...
    autodrive_p3.policy.model.ModelFolderError: .../config.json: model_type is 'llava', expected 'qwen2_5_vl'
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

MODEL_TYPE = "qwen2_5_vl"
PROCESSOR_FILES = ("processor_config.json", "preprocessor_config.json")
TOKENIZER_FILES = ("tokenizer.json",)


class ModelFolderError(ValueError):
    """A model folder is missing a file or a field; the message names the file and the field."""


def check_model_folder(path: str | Path) -> dict[str, Any]:
    """Check that ``path`` is a loadable Qwen2.5-VL folder without loading the weights; returns a summary.

    The summary (for metrics and logs): number of weight files and bytes, vocabulary size, text hidden size and
    depth, vision depth.
    """
    path = Path(path)
    cfg_file = path / "config.json"
    if not cfg_file.is_file():
        raise ModelFolderError(f"{cfg_file}: not found (is {path} a Hugging Face model folder?)")
    try:
        cfg = json.loads(cfg_file.read_text())
    except json.JSONDecodeError as e:
        raise ModelFolderError(f"{cfg_file}: not valid JSON ({e})") from e
    if cfg.get("model_type") != MODEL_TYPE:
        raise ModelFolderError(f"{cfg_file}: model_type is {cfg.get('model_type')!r}, expected {MODEL_TYPE!r}")
    weights = sorted(path.glob("*.safetensors"))
    if not weights:
        pickled = sorted(p.name for p in path.glob("*.bin"))
        why = f" (only pickled weights {pickled}; convert them to safetensors)" if pickled else ""
        raise ModelFolderError(f"{path}: no *.safetensors weights{why}")
    if not any((path / f).is_file() for f in PROCESSOR_FILES):
        raise ModelFolderError(f"{path}: no processor config (one of {PROCESSOR_FILES})")
    if not any((path / f).is_file() for f in TOKENIZER_FILES):
        raise ModelFolderError(f"{path}: no tokenizer ({TOKENIZER_FILES})")
    text = cfg.get("text_config") or cfg  # old checkpoints keep the text fields at the top level
    vision = cfg.get("vision_config") or {}
    for key in ("vocab_size", "hidden_size", "num_hidden_layers"):
        if key not in text:
            raise ModelFolderError(f"{cfg_file}: text_config.{key} missing")
    if "depth" not in vision:
        raise ModelFolderError(f"{cfg_file}: vision_config.depth missing")
    return {
        "weight_files": len(weights),
        "weight_bytes": sum(w.stat().st_size for w in weights),
        "vocab_size": int(text["vocab_size"]),
        "hidden_size": int(text["hidden_size"]),
        "num_hidden_layers": int(text["num_hidden_layers"]),
        "vision_depth": int(vision["depth"]),
    }


def link_model_folder(src: str | Path, dst: str | Path) -> Path:
    """Make ``dst`` a folder of symlinks to ``src``'s files (a checked local checkpoint used as is, not copied)."""
    src, dst = Path(src).resolve(), Path(dst)
    dst.mkdir(parents=True, exist_ok=True)
    for f in sorted(src.iterdir()):
        if f.is_file():
            link = dst / f.name
            if link.is_symlink() or link.exists():
                link.unlink()
            os.symlink(f, link)
    return dst


def load_policy(path: str | Path, dtype: Any = None, device: str | None = None):
    """``(model, processor)`` from a checked folder; ``dtype`` e.g. ``torch.bfloat16`` (default: the saved one)."""
    from transformers import AutoModelForImageTextToText, AutoProcessor

    check_model_folder(path)
    processor = AutoProcessor.from_pretrained(path, trust_remote_code=False)
    model = AutoModelForImageTextToText.from_pretrained(
        path, trust_remote_code=False, use_safetensors=True, dtype=dtype or "auto"
    )
    if device is not None:
        model.to(device)
    return model.eval(), processor
