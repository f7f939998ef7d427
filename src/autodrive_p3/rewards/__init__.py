"""P3-GRPO rewards: format, perception, prediction, planning (+ NAVSIM PDMS), TRL's reward signature.

``REWARDS`` is the one registry, a plain dict of ready-to-use reward callables with the documented defaults
(IoU threshold 0.5, L2_max 5 m, hard format gate on). Training builds them from params instead::

    funcs, weights = build_rewards(params.rewards, pdms_cases=load_metric_cases(path))  # NAVSIM
    GRPOTrainer(..., reward_funcs=funcs, args=GRPOConfig(..., reward_weights=weights))

The ``pdms`` entry of ``REWARDS`` has no metric cases; it returns None (not applicable) for nuScenes samples and
raises on a NAVSIM sample. Pure per-sample scores (also the evaluation's perception / prediction scores) are in
:mod:`autodrive_p3.metrics.scores`. The adaptive mode's group term (``rewards.adaptive``, built by the adaptive
stage over these) compares a group's fast and detailed answers.

Example:
    >>> sorted(REWARDS)
    ['format', 'pdms', 'perception', 'planning', 'prediction']
    >>> REWARDS["format"](["not an answer"])
    [0.0]
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from autodrive_p3.config import RewardsConfig
from autodrive_p3.rewards.adaptive import AdaptiveReward, ThinksReward, adaptive_bonus
from autodrive_p3.rewards.functions import (
    FormatReward,
    PdmsReward,
    PerceptionReward,
    PlanningReward,
    PredictionReward,
    TotalReward,
    answer_to_navsim_poses,
    load_metric_cases,
)

REWARDS: dict[str, Callable[..., list]] = {
    "format": FormatReward(),
    "perception": PerceptionReward(),
    "prediction": PredictionReward(),
    "planning": PlanningReward(),
    "pdms": PdmsReward(),
}


def build_rewards(
    cfg: RewardsConfig,
    pdms_cases: Mapping[str, dict] | None = None,
    pdms_scorer: Callable[..., Mapping[str, float]] | None = None,
    pdms_processes: int = 1,
) -> tuple[list[Callable[..., list]], list[float]]:
    """Reward callables and their weights (TRL ``reward_funcs`` / ``reward_weights``), in REWARDS order.

    The PDMS term is included when ``pdms_cases`` is given (NAVSIM training); ``pdms_scorer`` defaults to
    ``autodrive_p3.metrics.pdms.score``; ``pdms_processes > 1`` scores its trajectories in that many spawned
    workers (``metrics.pdms_pool``).
    """
    gate = cfg.format_gate
    funcs: list[Callable[..., list]] = [
        FormatReward(),
        PerceptionReward(cfg.iou_threshold, gate),
        PredictionReward(cfg.iou_threshold, gate),
        PlanningReward(cfg.l2_max, gate),
    ]
    w = cfg.weights
    weights = [w.format, w.perception, w.prediction, w.planning]
    if pdms_cases is not None:
        funcs.append(PdmsReward(pdms_cases, pdms_scorer, cfg.pdms_version, format_gate=gate, processes=pdms_processes))
        weights.append(w.pdms)
    return funcs, weights


__all__ = [
    "REWARDS",
    "AdaptiveReward",
    "ThinksReward",
    "adaptive_bonus",
    "FormatReward",
    "PdmsReward",
    "PerceptionReward",
    "PlanningReward",
    "PredictionReward",
    "TotalReward",
    "answer_to_navsim_poses",
    "build_rewards",
    "load_metric_cases",
]
