"""The adaptive-mode reward term: per scene, a bonus for the thinking choice the group's own rewards back.

In adaptive mode (docs/thinking-modes.md) the model decides per scene whether to reason (:func:`answer.thinks`).
GRPO samples a group of completions of one prompt; some answer fast, some reason. With ``r`` the normalized P3
reward of each completion (the weighted P3 terms over the weights of the terms that apply to it, in [0, 1], as the
distillation threshold), ``f`` the **mean** ``r`` of the group's fast answers and ``d`` that of its detailed ones:

* a fast answer gets 1 when ``f >= d - margin``, or when the group has no detailed answer;
* a detailed answer gets 1 when ``d > f + margin`` (a group without a fast answer gives it 0);
* an unparsable answer chose neither format: 0, and it enters neither mean.

The mean, not the best, of each side: the question is which choice pays off on this scene under the current
policy, and the best of k draws favours whichever side was drawn more often. So reasoning must beat answering fast
by more than ``margin`` to be preferred: the fast answer is the default (it is ~7x cheaper here). A group with one
side only gets a constant term, which GRPO's group-relative advantage removes: the term only acts where the group
holds both choices.

Groups are the completions of one scene (the ``sample_id`` column) in a reward call; TRL calls the rewards on the
generation batch, whose groups are the ``num_generations`` consecutive completions of one prompt (a scene drawn
twice in one batch is one larger group: the same comparison).

Example:
    >>> adaptive_bonus([0.5, 0.8, 0.6, 0.0], [False, True, False, None], ["a"] * 4, margin=0.25)
    [1.0, 0.0, 1.0, 0.0]
    >>> adaptive_bonus([0.5, 0.8], [False, True], ["a", "a"], margin=0.1)  # reasoning gains 0.3 > 0.1
    [0.0, 1.0]
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from autodrive_p3.answer import thinks


def adaptive_bonus(
    rewards: Sequence[float], thinking: Sequence[bool | None], groups: Sequence[Any], margin: float
) -> list[float]:
    """1.0 / 0.0 per completion (see the module docstring). ``rewards``: normalized P3 rewards; ``thinking``: the
    :func:`answer.thinks` of each (None: unparsable); ``groups``: the scene of each (completions of one scene are
    compared)."""
    if not len(rewards) == len(thinking) == len(groups):
        raise ValueError(f"{len(rewards)} rewards, {len(thinking)} choices and {len(groups)} group keys")
    if margin < 0:
        raise ValueError(f"margin must be >= 0, got {margin}")
    sides: dict[Any, dict[bool, list[float]]] = {}
    for r, t, g in zip(rewards, thinking, groups, strict=True):
        if t is not None:
            sides.setdefault(g, {True: [], False: []})[t].append(float(r))
    out = []
    for t, g in zip(thinking, groups, strict=True):
        if t is None:
            out.append(0.0)
            continue
        detailed, fast = sides[g][True], sides[g][False]
        d = sum(detailed) / len(detailed) if detailed else None
        f = sum(fast) / len(fast) if fast else None
        # reasoning must pay more than the margin; answering fast wins unless reasoning beats it by more than it
        won = (f is not None and d > f + margin) if t else (d is None or f >= d - margin)
        out.append(1.0 if won else 0.0)
    return out


def normalized_total(
    funcs: Sequence[Callable[..., list]], weights: Sequence[float], completions: Sequence[Any], **columns: Any
) -> list[float]:
    """Per completion: sum(w * r) / sum(w) over the reward terms that apply to it (a term returning None, PDMS on a
    nuScenes row, is left out of both): in [0, 1] for rewards in [0, 1], on both benchmarks alike."""
    if len(funcs) != len(weights):
        raise ValueError(f"{len(funcs)} rewards but {len(weights)} weights")
    total = [0.0] * len(completions)
    applied = [0.0] * len(completions)
    for func, w in zip(funcs, weights, strict=True):
        for i, v in enumerate(func(completions, **columns)):
            if v is not None:
                total[i] += w * v
                applied[i] += w
    return [t / a if a > 0 else 0.0 for t, a in zip(total, applied, strict=True)]


class AdaptiveReward:
    """The adaptive term as a TRL reward function: :func:`adaptive_bonus` of the P3 rewards ``funcs`` / ``weights``
    (normalized, :func:`normalized_total`), grouped by the ``sample_id`` column. Its weight is ``adaptive.bonus``.

    The P3 terms are computed again here (the parse is cached, so this re-scores, it does not re-parse)."""

    def __init__(self, funcs: Sequence[Callable[..., list]], weights: Sequence[float], margin: float) -> None:
        if len(funcs) != len(weights):
            raise ValueError(f"{len(funcs)} rewards but {len(weights)} weights")
        if not 0.0 <= margin <= 1.0:
            raise ValueError(f"margin must be in [0, 1] (a normalized reward), got {margin}")
        self.funcs, self.weights, self.margin = list(funcs), [float(w) for w in weights], margin
        self.__name__ = "adaptive"

    def __call__(self, completions: Sequence[Any], **kwargs: Any) -> list[float]:
        if "sample_id" not in kwargs:
            raise KeyError(f"reward 'adaptive' needs the dataset column 'sample_id' (got columns: {sorted(kwargs)})")
        futures = kwargs.get("future")
        rewards = normalized_total(self.funcs, self.weights, completions, **kwargs)
        thinking = [thinks(c, None if futures is None else len(futures[i])) for i, c in enumerate(completions)]
        return adaptive_bonus(rewards, thinking, kwargs["sample_id"], self.margin)

    def __repr__(self) -> str:
        return f"AdaptiveReward({len(self.funcs)} terms, margin={self.margin})"


class ThinksReward:
    """1.0 for a completion that reasons, 0.0 otherwise (a fast or an unparsable one). Trained with weight 0: TRL
    logs its mean, the share of completions that reason, as ``rewards/thinks/mean`` (the think-fraction curve)."""

    def __init__(self) -> None:
        self.__name__ = "thinks"

    def __call__(self, completions: Sequence[Any], **kwargs: Any) -> list[float]:
        futures = kwargs.get("future")
        return [
            1.0 if thinks(c, None if futures is None else len(futures[i])) else 0.0 for i, c in enumerate(completions)
        ]

    def __repr__(self) -> str:
        return "ThinksReward()"
