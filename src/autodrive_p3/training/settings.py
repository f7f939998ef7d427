"""Training settings checked before anything is deleted or trained: the TRL config object built up front.

``sft.trainer`` / ``grpo.trainer`` are TRL's config dataclasses verbatim (STYLE.md 4). Building the object is what
validates them, so the stages build it before they reset a checkpoint folder or start the warm-up: a typo used to
fail only after the 81 s warm-up and after wiping the checkpoints. On top of TRL's own checks, the ranges TRL
leaves to fail late (a negative learning rate) or not at all (``num_train_epochs: -6`` trained 0 steps and
registered the untrained model) are checked here. Every error names params.yaml, the section and the key.

Example:
    >>> from dataclasses import dataclass
    >>> @dataclass
    ... class Args:
    ...     learning_rate: float = 1e-3
    ...     max_steps: int = -1
    ...     num_train_epochs: float = 1.0
    ...     per_device_train_batch_size: int = 8
    ...     gradient_accumulation_steps: int = 1
    >>> checked_args(lambda: Args(learning_rate=-1.0), "sft.trainer", {"learning_rate": -1.0}, rows=4)
    Traceback (most recent call last):
    ...
    autodrive_p3.training.settings.SettingsError: params.yaml: sft.trainer.learning_rate: must be > 0, got -1.0
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any


class SettingsError(ValueError):
    """A training setting is invalid; the message names params.yaml, the section and the key."""


def _named_key(message: str, settings: dict[str, Any]) -> str | None:
    """The setting an error message is about: the key it names, else the one whose (string) value it quotes."""
    named = next((k for k in settings if re.search(rf"\b{re.escape(k)}\b", message)), None)
    quoted = (
        k for k, v in settings.items() if isinstance(v, str) and v and re.search(rf"\b{re.escape(v)}\b", message)
    )
    return named or next(quoted, None)


def checked_args(
    build: Callable[[], Any],
    section: str,
    settings: dict[str, Any],
    rows: int | Callable[[Any], int],
    world_size: int = 1,
):
    """``build()`` (a TRL config from ``settings``) with every failure named, then range and step-count checks.

    ``rows``: training examples per epoch as the dataloader sees them, or a function of the built config giving
    them (GRPO: prompts x ``num_generations``). Returns the built object.
    """
    where = f"params.yaml: {section}"
    try:
        args = build()
    except TypeError as e:
        m = re.search(r"unexpected keyword argument '(\w+)'", str(e))
        key = m.group(1) if m else _named_key(str(e), settings)
        raise SettingsError(
            f"{where}.{key}: not a setting of {section} (a typo?)" if key else f"{where}: {e}"
        ) from None
    except ValueError as e:
        key = _named_key(str(e), settings)
        raise SettingsError(f"{where}{'.' + key if key else ''}: {e}") from None

    def bad(key: str, why: str) -> SettingsError:
        return SettingsError(f"{where}.{key}: {why}, got {getattr(args, key)!r}")

    if not args.learning_rate > 0 or not math.isfinite(args.learning_rate):
        raise bad("learning_rate", "must be > 0")
    for key in ("per_device_train_batch_size", "gradient_accumulation_steps"):
        if getattr(args, key) < 1:
            raise bad(key, "must be >= 1")
    if args.max_steps == 0 or args.max_steps < -1:
        raise bad("max_steps", "must be > 0, or -1 (the epochs decide)")
    if args.max_steps == -1:
        rows = rows(args) if callable(rows) else rows
        if not args.num_train_epochs > 0:
            raise bad("num_train_epochs", "must be > 0 when max_steps is -1 (0 steps would be trained)")
        batches = math.ceil(rows / (args.per_device_train_batch_size * world_size))
        per_epoch = max(batches // args.gradient_accumulation_steps, 1)
        if rows < 1 or math.ceil(args.num_train_epochs * per_epoch) < 1:
            raise bad("num_train_epochs", f"gives 0 training steps over {rows} rows")
    return args


def process_group_settings(env: dict[str, str] | None = None, cuda: bool | None = None) -> dict[str, Any]:
    """TRL settings a multi-process launch on a machine without CUDA needs (``{}`` otherwise).

    accelerate 1.16 counts the processes of a CUDA-less launch only when told which backend joins them: under
    DeepSpeed (``ACCELERATE_USE_DEEPSPEED``, CPU accelerator) ``ddp_backend: gloo``, else ``use_cpu`` (DDP over
    gloo). Without them every rank of a two-machine CPU launch trained alone (DeepSpeed: "train_batch_size is not
    equal to micro_batch_per_gpu * gradient_acc_step * world_size 1 != 1 * 1 * 2"). params.yaml still wins.

    Example:
        >>> process_group_settings({"WORLD_SIZE": "2"}, cuda=False)
        {'use_cpu': True}
        >>> process_group_settings({"WORLD_SIZE": "2", "ACCELERATE_USE_DEEPSPEED": "true"}, cuda=False)
        {'ddp_backend': 'gloo'}
        >>> process_group_settings({"WORLD_SIZE": "1"}, cuda=False)  # one process, or CUDA: nothing to add
        {}
    """
    import os

    env = os.environ if env is None else env
    if int(env.get("WORLD_SIZE", "1")) <= 1:
        return {}
    if cuda is None:
        import torch

        cuda = torch.cuda.is_available()
    if cuda:
        return {}
    if env.get("ACCELERATE_USE_DEEPSPEED", "false").lower() == "true":
        return {"ddp_backend": "gloo"}
    return {"use_cpu": True}
