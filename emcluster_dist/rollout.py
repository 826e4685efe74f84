"""Run episodes of one policy on one task."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import gymnasium as gym
import numpy as np

from emcluster_dist.algorithms import Algorithm
from emcluster_dist.types import NonFinite, Transition

# Called with every transition of a training episode; returns the metrics of each update it made.
StepHook = Callable[[Transition], list[dict[str, float]]]


class MetricMeans:
    """Running means of update metrics, each over the updates that reported it."""

    def __init__(self):
        self.sums: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self.updates = 0

    def add(self, metrics: dict[str, float]) -> None:
        self.updates += 1
        for key, value in metrics.items():
            self.sums[key] = self.sums.get(key, 0.0) + value
            self.counts[key] = self.counts.get(key, 0) + 1

    def merge(self, other: "MetricMeans") -> None:
        self.updates += other.updates
        for key, value in other.sums.items():
            self.sums[key] = self.sums.get(key, 0.0) + value
            self.counts[key] = self.counts.get(key, 0) + other.counts[key]

    def means(self) -> dict[str, float]:
        return {key: self.sums[key] / self.counts[key] for key in self.sums}


@dataclass
class Episode:
    """The outcome of one episode: undiscounted return, length, and the learning done in it.

    `nonfinite` names what was not finite if the episode was cut there (skip mode)."""

    ret: float
    steps: int
    terminated: bool
    metrics: MetricMeans
    nonfinite: str | None = None


def nonfinite(reward: float, obs) -> str | None:
    """What is NaN or inf in a step's reward or (float) observation, or None."""
    if not math.isfinite(reward):
        return f"reward {reward}"
    if isinstance(obs, np.ndarray) and obs.dtype.kind == "f" and not np.isfinite(obs).all():
        return "observation " + np.array2string(obs, threshold=8)
    return None


def run_episode(algo: Algorithm, env: gym.Env, task: int, rng: np.random.Generator,
                *, explore: bool, reseed: bool, on_step: StepHook | None = None,
                stop_on_nonfinite: bool = True) -> Episode:
    """One episode from reset to termination or truncation.

    With `reseed`, the environment's own generator is reseeded from `rng`
    (callers do this on an environment's first episode in a unit of work, so
    that the unit is fixed by the caller's stream; later resets continue the
    environment's generator). `on_step` sees every transition as it happens:
    the learner's hook updates an online algorithm, or fills replay and runs
    the updates that are due.

    A NaN or inf reward or observation raises NonFinite (naming the task and
    step) or, without `stop_on_nonfinite`, ends the episode before that step,
    which is then neither counted nor learned from.
    """
    obs, _ = env.reset(seed=int(rng.integers(2**31)) if reseed else None)
    total, steps = 0.0, 0
    metrics = MetricMeans()
    while True:
        action = algo.act(obs, task, explore, rng)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        bad = nonfinite(reward, next_obs)
        if bad:
            if stop_on_nonfinite:
                raise NonFinite(f"task {task}, step {steps + 1} of the episode: non-finite {bad} "
                                "(faults.on_nonfinite=stop)")
            return Episode(total, steps, False, metrics, bad)
        total += reward
        steps += 1
        if on_step is not None:
            for m in on_step(Transition(obs, action, reward, next_obs, terminated, truncated, task)):
                metrics.add(m)
        if terminated or truncated:
            return Episode(total, steps, bool(terminated), metrics)
        obs = next_obs
