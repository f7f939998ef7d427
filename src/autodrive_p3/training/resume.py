"""Exact resume of the training stages: what a checkpoint was trained from, where to resume, and its weights.

A rerun of a killed stage must end with the weights an uninterrupted run ends with. Three things make that so:

* :func:`fingerprint` / :func:`resume_point`: a checkpoint folder is resumed only under the fingerprint of what it
  was trained from (params, sample ids, base model config); a changed fingerprint starts afresh.
* :func:`load_checkpoint_weights`: transformers 5 saves Qwen2.5-VL checkpoints under the legacy key names
  (``model.embed_tokens.weight``) while the model in memory has the new ones
  (``model.language_model.embed_tokens.weight``). ``Trainer._load_from_checkpoint`` loads the file with a
  non-strict ``load_state_dict``, so only ``lm_head.weight`` matched and training went on from the *untrained*
  weights. The checkpoint is loaded here through ``from_pretrained`` (which converts the key names) and copied in
  strictly: a missing key is an error, never a warning. :class:`ExactResumeMixin` puts it into a trainer.
* :func:`last_step` / :func:`log_history`: the step a checkpoint holds (GRPO resumed at its final checkpoint must
  not train again) and the trainer's log history, which ``trainer_state.json`` carries across the resume, so the
  curve keeps the steps before it.

Example:
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp()) / "ckpts"
    >>> resume_point(d, "abc") is None and (d / "fingerprint.txt").read_text()
    'abc\\n'
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

from transformers.trainer_utils import get_last_checkpoint


def fingerprint(trainer_cfg: dict[str, Any], samples: list, model_dir: str | Path, extra: dict) -> str:
    """What a checkpoint was trained from; a checkpoint is only resumed under the same fingerprint."""
    config = json.loads((Path(model_dir) / "config.json").read_text())
    blob = json.dumps(
        {"trainer": trainer_cfg, "samples": [s.sample_id for s in samples], "model": config, **extra},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()


def last_complete_checkpoint(ckpt_dir: Path) -> str | None:
    """The newest ``checkpoint-N`` that was written whole; newer partial ones are removed.

    The Trainer writes a checkpoint in place (weights, optimizer, RNG states, ``trainer_state.json`` last), so a
    process killed while saving leaves a folder ``get_last_checkpoint`` would pick and the resume would fail on.
    """
    while (last := get_last_checkpoint(str(ckpt_dir))) is not None:
        ckpt = Path(last)
        weights = (ckpt / "model.safetensors").is_file() or (ckpt / "model.safetensors.index.json").is_file()
        if (ckpt / "trainer_state.json").is_file() and (weights or any(ckpt.glob("global_step*"))):
            return last
        shutil.rmtree(ckpt)  # half-written when the process died
    return None


def resume_point(ckpt_dir: Path, print_: str) -> str | None:
    """The last complete checkpoint in ``ckpt_dir`` if its fingerprint file matches ``print_``, else None (the
    folder is reset).

    Call it only after every setting has been validated: a changed fingerprint deletes the old checkpoints.
    """
    stamp = ckpt_dir / "fingerprint.txt"
    if ckpt_dir.is_dir() and stamp.is_file() and stamp.read_text().strip() == print_:
        return last_complete_checkpoint(ckpt_dir)
    shutil.rmtree(ckpt_dir, ignore_errors=True)
    ckpt_dir.mkdir(parents=True)
    stamp.write_text(print_ + "\n")
    return None


def last_step(checkpoint: str | Path) -> int:
    """The global step a ``checkpoint-N`` folder was saved at (its ``trainer_state.json``, else the name)."""
    state = Path(checkpoint) / "trainer_state.json"
    if state.is_file():
        return int(json.loads(state.read_text())["global_step"])
    return int(str(checkpoint).rsplit("-", 1)[1])


def load_checkpoint_weights(model, checkpoint: str | Path) -> None:
    """Copy a checkpoint folder's weights into ``model`` strictly, with the key names converted on load."""
    import torch

    loaded = type(model).from_pretrained(
        str(checkpoint), dtype=next(model.parameters()).dtype, use_safetensors=True, trust_remote_code=False
    )
    with torch.no_grad():
        model.load_state_dict(loaded.state_dict(), strict=True)  # a missing or unexpected key raises


class ExactResumeMixin:
    """Trainer mixin: resume loads the checkpoint's weights strictly (see the module docstring).

    Only a full safetensors model folder is ours; DeepSpeed and FSDP resume through their own checkpoint engines
    (the Trainer does not call this under DeepSpeed), adapter folders through the Trainer's own path.
    """

    def _load_from_checkpoint(self, resume_from_checkpoint: str, model=None) -> None:
        ckpt = Path(resume_from_checkpoint)
        full = (ckpt / "model.safetensors").is_file() or (ckpt / "model.safetensors.index.json").is_file()
        if not full or self.is_fsdp_enabled:
            return super()._load_from_checkpoint(resume_from_checkpoint, model)
        load_checkpoint_weights(model if model is not None else self.model, ckpt)


def train_or_restore(trainer, resume: str | None) -> None:
    """``trainer.train`` from ``resume``; a checkpoint already at ``max_steps`` is only loaded (weights, state).

    Resumed at its final checkpoint with an epoch longer than ``max_steps``, the Trainer's loop skips the done
    batches and then trains one more step before it checks the limit (GRPO ran a third step with max_steps 2).
    """
    from transformers import TrainerState

    if resume and 0 < trainer.args.max_steps <= last_step(resume):
        trainer._load_from_checkpoint(resume)
        trainer.state = TrainerState.load_from_json(str(Path(resume) / "trainer_state.json"))
    else:
        trainer.train(resume_from_checkpoint=resume)


def log_history(trainer) -> list[dict[str, Any]]:
    """The trainer's log entries, those restored from the checkpoint's ``trainer_state.json`` included."""
    return [dict(e) for e in trainer.state.log_history if "step" in e]
