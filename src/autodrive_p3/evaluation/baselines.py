"""The paper's simple baselines, answering in the model's own six-tag format so they are scored the same way.

* ``constant_velocity``: keep the current velocity for the whole horizon (nuScenes: ``speed`` straight ahead;
  NAVSIM: ``vx`` forward and ``vy`` lateral from the ego status). Also THE fallback trajectory for an unparsable
  model answer (:mod:`autodrive_p3.evaluation.scoring`), so a model that never parses scores like this baseline.
* ``ego_mlp``: an ego-status MLP (AD-MLP style) trained on the train split of the same benchmark: inputs speed,
  ego status, history and the command, output the future waypoints. No perception.
* ``gt``: the ground-truth answer (labels rendered by :func:`answer.target_text`): the sanity upper bound.

Trajectory-only baselines answer empty perception / prediction lists; their ``perceives`` flag is False so the
report leaves their perception and prediction scores out instead of scoring them as misses.

Example:
    >>> from autodrive_p3.types import Sample
    >>> s = Sample(sample_id="a", source="nuscenes", split="test", scene="s", frames=("f.jpg",), image_size=(448, 252),
    ...            speed=2.0, history=[(0, -1)] * 6, command="straight", future=[(0, 1)] * 6)
    >>> constant_velocity(s)[:2]
    [[0.0, 1.0], [0.0, 2.0]]
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch

from autodrive_p3.answer import Mode, target_text
from autodrive_p3.policy.generate import Generation, Progress
from autodrive_p3.types import COMMANDS, HISTORY, HORIZON, STEP_S, Sample

BASELINES = ("constant_velocity", "ego_mlp", "gt")


def constant_velocity(sample: Sample) -> list[list[float]]:
    """float [T, 2] answer-frame waypoints at the current velocity (NAVSIM vy is to the left: answer x = -vy).

    Rounded to the answer format's 2 decimals, so the baseline's parsed answer and the fallback are identical.
    """
    if sample.source == "navsim":
        vx, vy = sample.ego_status[0], sample.ego_status[1]
        right, forward = -vy, vx
    else:
        right, forward = 0.0, sample.speed
    steps = range(1, HORIZON[sample.source] + 1)
    return [[round(right * STEP_S * k, 2) + 0.0, round(forward * STEP_S * k, 2) + 0.0] for k in steps]


def plan_answer(sample: Sample, points) -> str:
    """A six-tag answer with no key objects and ``points`` as the plan (the one renderer, fast mode)."""
    plan = dataclasses.replace(sample, future=[tuple(p[:2]) for p in points], key_objects=(), future_heading=())
    return target_text(plan, "fast")


def features(sample: Sample) -> np.ndarray:
    """float [F]: speed, ego status (zeros for nuScenes), history (flattened), command one-hot."""
    status = list(sample.ego_status) or [0.0] * 4
    hist = np.asarray(sample.history, dtype=np.float64).reshape(-1)
    n = 2 * HISTORY[sample.source]
    hist = np.pad(hist[-n:], (n - min(n, hist.size), 0))  # left-pad a short history with zeros
    command = [float(sample.command == c) for c in COMMANDS]
    return np.concatenate([[sample.speed], status, hist, command])


class EgoMLP:
    """Two-layer MLP from :func:`features` to the flattened future; inputs and targets standardised."""

    def __init__(self, hidden: int, epochs: int, lr: float, seed: int) -> None:
        self.hidden, self.epochs, self.lr, self.seed = hidden, epochs, lr, seed
        self.net: torch.nn.Module | None = None

    def fit(self, samples: list[Sample]) -> list[float]:
        """Full-batch Adam on MSE; returns the loss curve."""
        if not samples:
            raise ValueError("ego_mlp: no train samples to fit")
        torch.manual_seed(self.seed)
        x = np.stack([features(s) for s in samples])
        y = np.stack([np.asarray(s.future, dtype=np.float64).reshape(-1) for s in samples])
        self.x_mu, self.x_sd = x.mean(0), x.std(0) + 1e-6
        self.y_mu, self.y_sd = y.mean(0), y.std(0) + 1e-6
        xt = torch.tensor((x - self.x_mu) / self.x_sd, dtype=torch.float32)
        yt = torch.tensor((y - self.y_mu) / self.y_sd, dtype=torch.float32)
        self.net = torch.nn.Sequential(
            torch.nn.Linear(x.shape[1], self.hidden), torch.nn.ReLU(), torch.nn.Linear(self.hidden, y.shape[1])
        )
        opt = torch.optim.Adam(self.net.parameters(), lr=self.lr)
        curve = []
        for _ in range(self.epochs):
            opt.zero_grad()
            loss = torch.nn.functional.mse_loss(self.net(xt), yt)
            loss.backward()
            opt.step()
            curve.append(loss.item())
        return curve

    def predict(self, sample: Sample) -> list[list[float]]:
        with torch.no_grad():
            x = torch.tensor((features(sample) - self.x_mu) / self.x_sd, dtype=torch.float32)
            y = self.net(x[None])[0].numpy() * self.y_sd + self.y_mu
        return y.reshape(-1, 2).tolist()


class BaselinePolicy:
    """A baseline behind the generation-backend interface: ``generate(samples, mode) -> [Generation]``."""

    def __init__(self, name: str, mlps: dict[str, EgoMLP] | None = None) -> None:
        if name not in BASELINES:
            raise ValueError(f"unknown baseline {name!r} (known: {BASELINES})")
        if name == "ego_mlp" and not mlps:
            raise ValueError("ego_mlp needs one fitted EgoMLP per benchmark")
        self.name, self.mlps = name, mlps or {}
        self.perceives = name == "gt"  # trajectory-only baselines answer no key objects

    def answer(self, sample: Sample, mode: Mode) -> str:
        if self.name == "gt":
            return target_text(sample, mode)
        if self.name == "constant_velocity":
            return plan_answer(sample, constant_velocity(sample))
        return plan_answer(sample, self.mlps[sample.source].predict(sample))

    def generate(self, samples: list[Sample], mode: Mode, progress: Progress | None = None) -> list[Generation]:
        out = []
        for s in samples:
            t0 = time.perf_counter()
            text = self.answer(s, mode)
            out.append(Generation(s.sample_id, text, time.perf_counter() - t0, 0))
            if progress:
                progress(1)
        return out
