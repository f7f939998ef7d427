"""The adaptive thinking mode's training pieces (beyond the paper; AdaThinkDrive / AutoVLA): the model decides per
scene whether to reason, and GRPO rewards the choice that the group's own answers back.

The stage (``stages/adaptive.py``) wires them to the existing trainers:

* :func:`mixed_targets`: the warm start's targets, a seeded ``think_fraction`` of the prompts with the detailed
  answer (the P3-CoT), the rest with the fast one; the SFT stage's trainer (``training.sft.build_trainer`` with
  ``targets``) trains them on the adaptive prompt, so one model writes both formats and the prompt leaves the choice
  to it;
* :func:`adaptive_rewards`: the P3 rewards (``params.rewards``), the adaptive term
  (:class:`autodrive_p3.rewards.adaptive.AdaptiveReward`, weight ``adaptive.bonus``) and the think indicator
  (weight 0: TRL logs its mean, the think fraction of the rollouts);
* :func:`grpo_params`: ``params`` whose ``grpo`` section runs ``adaptive.grpo`` (``trl.GRPOConfig`` verbatim) on
  ``adaptive.sources``, so ``training.grpo.build_grpo_trainer`` (the video clip in the loss) is reused unchanged.

Example:
    >>> from autodrive_p3.types import Sample
    >>> s = [Sample(sample_id=str(i), source="nuscenes", split="train", scene="s", frames=("f.jpg",) * 6,
    ...      image_size=(448, 252), speed=3.0, history=[(0, -1.5)] * 6, command="straight",
    ...      future=[(0, 1.5 * (t + 1)) for t in range(6)], key_objects=[], think_perception="clear road")
    ...      for i in range(4)]
    >>> [t.startswith("<think_perception></think_perception>") for t in mixed_targets(s, 0.5, seed=0)]
    [True, False, True, False]
"""

from __future__ import annotations

import dataclasses
import random
from collections.abc import Callable, Sequence

from autodrive_p3.answer import target_text
from autodrive_p3.config import Params
from autodrive_p3.rewards import build_rewards
from autodrive_p3.rewards.adaptive import AdaptiveReward, ThinksReward
from autodrive_p3.types import Sample

VARIANT = "adaptive"  # the one GRPO variant of grpo_params: no overrides over adaptive.grpo


def mixed_targets(samples: Sequence[Sample], think_fraction: float, seed: int) -> list[str]:
    """One target per sample: ``round(think_fraction * n)`` of them (a seeded draw) detailed, the rest fast."""
    if not 0.0 <= think_fraction <= 1.0:
        raise ValueError(f"think_fraction must be in [0, 1], got {think_fraction}")
    n = len(samples)
    detailed = set(random.Random(seed).sample(range(n), round(think_fraction * n)))
    return [target_text(s, "detailed" if i in detailed else "fast") for i, s in enumerate(samples)]


def adaptive_rewards(params: Params, pdms_cases: dict[str, dict] | None = None) -> tuple[list[Callable], list[float]]:
    """The adaptive GRPO's reward functions and weights: the P3 terms (``params.rewards``; PDMS with
    ``pdms_cases``), then ``adaptive`` (weight ``adaptive.bonus``) and ``thinks`` (weight 0, a logged curve)."""
    funcs, weights = build_rewards(params.rewards, pdms_cases=pdms_cases)
    term = AdaptiveReward(funcs, weights, params.adaptive.margin)
    return [*funcs, term, ThinksReward()], [*weights, params.adaptive.bonus, 0.0]


def grpo_params(params: Params) -> Params:
    """``params`` with a ``grpo`` section that runs ``adaptive.grpo`` on ``adaptive.sources`` as the variant
    :data:`VARIANT` (mode auto: the warm-start folder records adaptive; no held-out set, no KL probe)."""
    cfg = params.adaptive
    grpo = dataclasses.replace(
        params.grpo,
        sources=cfg.sources,
        mode="auto",
        max_train_samples=cfg.max_train_samples,
        eval_samples=0,
        measure_kl=False,
        variant=VARIANT,
        ablations=(),
        variants={VARIANT: {}},
        trainer=dict(cfg.grpo),
    )
    return dataclasses.replace(params, grpo=grpo)
