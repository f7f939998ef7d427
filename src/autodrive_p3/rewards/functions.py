"""The P3-GRPO reward callables, with TRL's signature ``reward(completions, **dataset_columns) -> list[float]``.

Each reward is a small picklable class instance (parameters as plain attributes, ``__name__`` set for TRL's
logging). Completions are strings or TRL's conversational ``[{"role": "assistant", "content": ...}]`` form. The
dataset columns read are the Sample columns (DESIGN.md): ``key_objects`` (list of ``{"label", "bbox_2d",
"action", ...}``), ``future`` (``[[x, y], ...]``, answer frame; its length is the required waypoint count),
``source`` and ``metric_ref`` (PDMS). Other columns TRL passes (``prompts``, ``completion_ids``,
``trainer_state``, ...) are ignored.

**Format gate** (``format_gate=True``, the authors' release): a completion whose format reward is 0 gets 0 from
every reward, so the weighted total is 0. With the gate off, a component reward still scores its own answer
section when that section parsed (the rest of the answer may be malformed); a section that did not parse scores 0.

The parse is cached (``answer.parse``), so the rewards of one GRPO step parse each completion once.

Example:
    >>> text = ('<think_perception></think_perception><answer_perception>[]</answer_perception>'
    ...         '<think_prediction></think_prediction><answer_prediction>[]</answer_prediction>'
    ...         '<think_planning></think_planning><answer_planning>[[0, 1], [0, 2]]</answer_planning>')
    >>> cols = {"key_objects": [[]], "future": [[[0, 1], [0, 2]]]}
    >>> [r([text], **cols) for r in (FormatReward(), PerceptionReward(), PredictionReward(), PlanningReward())]
    [[1.0], [1.0], [1.0], [1.0]]
    >>> PlanningReward()(["no tags"], **cols)
    [0.0]
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from autodrive_p3.answer import parse
from autodrive_p3.frames import answer_to_navsim, travel_headings
from autodrive_p3.metrics.pdms_pool import PdmsPool
from autodrive_p3.metrics.scores import (
    DEFAULT_IOU_THRESHOLD,
    DEFAULT_L2_MAX,
    perception_score,
    planning_score,
    prediction_score,
)


def _column(kwargs: Mapping[str, Any], name: str, n: int, reward: str) -> Sequence[Any]:
    if name not in kwargs or kwargs[name] is None:
        raise KeyError(f"reward {reward!r} needs the dataset column {name!r} (got columns: {sorted(kwargs)})")
    col = kwargs[name]
    if len(col) != n:
        raise ValueError(f"reward {reward!r}: column {name!r} has {len(col)} values for {n} completions")
    return col


def _n_waypoints(kwargs: Mapping[str, Any], i: int) -> int | None:
    future = kwargs.get("future")
    return None if future is None else len(future[i])


def _section(completion: Any, tag: str, n_waypoints: int | None, gate: bool) -> Any:
    """The parsed value of one answer section, or None (unparsable, or gated by a format failure)."""
    answer = parse(completion, n_waypoints)
    if answer.ok:
        return getattr(answer, _FIELD[tag])
    return None if gate else answer.sections.get(tag)


_FIELD = {"answer_perception": "perception", "answer_prediction": "prediction", "answer_planning": "planning"}


def _check_threshold(iou_threshold: float) -> None:
    if not 0.0 < iou_threshold <= 1.0:
        raise ValueError(f"iou_threshold must be in (0, 1], got {iou_threshold}")


class FormatReward:
    """1.0 if the completion is a well-formed P3 answer (with ``len(future)`` waypoints when given), else 0.0."""

    def __init__(self) -> None:
        self.__name__ = "format"

    def __call__(self, completions: Sequence[Any], **kwargs: Any) -> list[float]:
        return [1.0 if parse(c, _n_waypoints(kwargs, i)).ok else 0.0 for i, c in enumerate(completions)]

    def __repr__(self) -> str:
        return "FormatReward()"


class PerceptionReward:
    """IoU_avg x (0.5 P + 0.5 R) of ``answer_perception`` against the ``key_objects`` boxes."""

    def __init__(self, iou_threshold: float = DEFAULT_IOU_THRESHOLD, format_gate: bool = True) -> None:
        _check_threshold(iou_threshold)
        self.iou_threshold = iou_threshold
        self.format_gate = format_gate
        self.__name__ = "perception"

    def __call__(self, completions: Sequence[Any], **kwargs: Any) -> list[float]:
        gts = _column(kwargs, "key_objects", len(completions), self.__name__)
        out = []
        for i, c in enumerate(completions):
            objs = _section(c, "answer_perception", _n_waypoints(kwargs, i), self.format_gate)
            if objs is None:
                out.append(0.0)
                continue
            gt = [o["bbox_2d"] for o in gts[i]]
            out.append(perception_score([o.bbox_2d for o in objs], gt, self.iou_threshold))
        return out

    def __repr__(self) -> str:
        return f"PerceptionReward(iou_threshold={self.iou_threshold}, format_gate={self.format_gate})"


class PredictionReward:
    """IoU-weighted action accuracy x detection term of ``answer_prediction`` against ``key_objects``."""

    def __init__(self, iou_threshold: float = DEFAULT_IOU_THRESHOLD, format_gate: bool = True) -> None:
        _check_threshold(iou_threshold)
        self.iou_threshold = iou_threshold
        self.format_gate = format_gate
        self.__name__ = "prediction"

    def __call__(self, completions: Sequence[Any], **kwargs: Any) -> list[float]:
        gts = _column(kwargs, "key_objects", len(completions), self.__name__)
        out = []
        for i, c in enumerate(completions):
            objs = _section(c, "answer_prediction", _n_waypoints(kwargs, i), self.format_gate)
            if objs is None:
                out.append(0.0)
                continue
            out.append(
                prediction_score(
                    [o.bbox_2d for o in objs],
                    [o.action for o in objs],
                    [o["bbox_2d"] for o in gts[i]],
                    [o["action"] for o in gts[i]],
                    self.iou_threshold,
                )
            )
        return out

    def __repr__(self) -> str:
        return f"PredictionReward(iou_threshold={self.iou_threshold}, format_gate={self.format_gate})"


class PlanningReward:
    """2 / (1 + exp(clip(mean L2, 0, l2_max))) of ``answer_planning`` against ``future`` (x, y only)."""

    def __init__(self, l2_max: float = DEFAULT_L2_MAX, format_gate: bool = True) -> None:
        if not l2_max > 0:
            raise ValueError(f"l2_max must be > 0, got {l2_max}")
        self.l2_max = l2_max
        self.format_gate = format_gate
        self.__name__ = "planning"

    def __call__(self, completions: Sequence[Any], **kwargs: Any) -> list[float]:
        futures = _column(kwargs, "future", len(completions), self.__name__)
        out = []
        for i, c in enumerate(completions):
            plan = _section(c, "answer_planning", len(futures[i]), self.format_gate)
            out.append(0.0 if plan is None else planning_score(plan, futures[i], self.l2_max))
        return out

    def __repr__(self) -> str:
        return f"PlanningReward(l2_max={self.l2_max}, format_gate={self.format_gate})"


def answer_to_navsim_poses(points: Sequence[Sequence[float]]) -> np.ndarray:
    """float (T, 3) NAVSIM poses (x fwd, y left, heading) from answer-frame waypoints [x, y] or [x, y, heading].

    Without headings, each pose's heading is the direction of travel from the previous point (the origin for the
    first); a step shorter than 1 cm keeps the previous heading (0 at the start).

    >>> answer_to_navsim_poses([[0.0, 1.0], [-1.0, 2.0]]).round(4).tolist()
    [[1.0, 0.0, 0.0], [2.0, 1.0, 0.7854]]
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[1] == 2:
        p = np.column_stack([p, travel_headings(p)])
    return answer_to_navsim(p) + 0.0  # + 0.0: no negative zeros


def load_metric_cases(path: str | Path) -> dict[str, dict[str, Any]]:
    """``token -> metric case`` from a ``p3-metric-case/1`` JSONL file, each case validated (errors name file:line)."""
    from autodrive_p3.metrics.metric_case import read_cases

    return {case["token"]: case for case in read_cases(path)}


def _default_scorer(case: dict, poses: np.ndarray, version: str, human_penalty_filter: bool) -> dict:
    from autodrive_p3.metrics.pdms import score  # P3-08's scorer; imported on first use

    return score(case, poses, version=version, human_penalty_filter=human_penalty_filter)


class PdmsReward:
    """NAVSIM PDM score of ``answer_planning`` against the sample's metric case (``metric_ref``); in [0, 1].

    ``scorer(case, poses, version=..., human_penalty_filter=...) -> {"score": float, ...}`` defaults to
    ``autodrive_p3.metrics.pdms.score``; ``cases`` maps metric-case tokens to cases (``load_metric_cases``).
    Each trajectory is scored alone (EP is normalised by the best proposal in one call, so never batch a group).
    Non-NAVSIM samples get None (TRL: not applicable, left out of the weighted sum); a NAVSIM sample whose
    planning answer does not parse gets 0.0.

    ``processes > 1`` scores the trajectories of a call in a persistent ``metrics.pdms_pool.PdmsPool`` of that many
    worker processes (spawned, safe beside CUDA and threads; the cases and the scorer are sent once
    per worker, so the scorer must be a module-level function). The pool is not pickled and ends with :meth:`close`.
    """

    def __init__(
        self,
        cases: Mapping[str, dict] | None = None,
        scorer: Callable[..., Mapping[str, float]] | None = None,
        version: str = "v1",
        human_penalty_filter: bool = False,
        format_gate: bool = True,
        processes: int = 1,
    ) -> None:
        if version not in ("v1", "v2"):
            raise ValueError(f"version must be 'v1' or 'v2', got {version!r}")
        if processes < 1:
            raise ValueError(f"processes must be >= 1, got {processes}")
        self.cases = cases
        self.scorer = scorer
        self.version = version
        self.human_penalty_filter = human_penalty_filter
        self.format_gate = format_gate
        self.processes = processes
        self._pool: PdmsPool | None = None
        self.__name__ = "pdms"

    def __call__(self, completions: Sequence[Any], **kwargs: Any) -> list[float | None]:
        n = len(completions)
        sources = _column(kwargs, "source", n, self.__name__)
        refs = _column(kwargs, "metric_ref", n, self.__name__)
        futures = kwargs.get("future")
        out: list[float | None] = []
        jobs: list[tuple[int, str, np.ndarray]] = []
        for i, c in enumerate(completions):
            if sources[i] != "navsim":
                out.append(None)
                continue
            plan = _section(c, "answer_planning", None if futures is None else len(futures[i]), self.format_gate)
            out.append(0.0)
            if plan is None:
                continue
            if self.cases is None or refs[i] not in self.cases:
                raise KeyError(f"reward 'pdms': no metric case for metric_ref {refs[i]!r} (build with cases=...)")
            jobs.append((i, refs[i], answer_to_navsim_poses(plan)))
        args = (self.version, self.human_penalty_filter)
        if self.processes > 1 and len(jobs) > 1:
            if self._pool is None:
                self._pool = PdmsPool(self.processes, cases=self.cases, scorer=self.scorer)
            scores = self._pool.map(_pdms_worker_score, [(ref, poses, *args) for _, ref, poses in jobs])
        else:
            scorer = self.scorer or _default_scorer
            scores = (_pdms_score(scorer, self.cases[ref], poses, *args) for _, ref, poses in jobs)
        for (i, _, _), value in zip(jobs, scores, strict=True):
            out[i] = value
        return out

    def close(self) -> None:
        """Stop the worker processes (if any)."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_pool": None}

    def __repr__(self) -> str:
        n = "None" if self.cases is None else f"<{len(self.cases)} cases>"
        return f"PdmsReward(cases={n}, version={self.version!r}, human_penalty_filter={self.human_penalty_filter})"


def _pdms_score(scorer: Callable[..., Mapping[str, float]], case: dict, poses: np.ndarray, version, hpf) -> float:
    return float(scorer(case, poses, version=version, human_penalty_filter=hpf)["score"])


def _pdms_worker_score(context: dict[str, Any], job: tuple[str, np.ndarray, str, bool]) -> float:
    # context = the PdmsPool's: the cases and the scorer, sent once per worker
    ref, poses, version, hpf = job
    return _pdms_score(context["scorer"] or _default_scorer, context["cases"][ref], poses, version, hpf)


class TotalReward:
    """The weighted sum of several rewards (None entries skipped, as TRL's ``nansum``), for evaluation and tests."""

    def __init__(self, rewards: Sequence[Callable[..., list]], weights: Sequence[float]) -> None:
        if len(rewards) != len(weights):
            raise ValueError(f"{len(rewards)} rewards but {len(weights)} weights")
        self.rewards = list(rewards)
        self.weights = [float(w) for w in weights]
        self.__name__ = "total"

    def __call__(self, completions: Sequence[Any], **kwargs: Any) -> list[float]:
        total = [0.0] * len(completions)
        for reward, w in zip(self.rewards, self.weights, strict=True):
            for i, v in enumerate(reward(completions, **kwargs)):
                if v is not None:
                    total[i] += w * v
        return total
