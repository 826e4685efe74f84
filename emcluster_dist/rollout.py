"""Run episodes of one policy on one task."""
from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from emcluster_dist.algorithms import Algorithm
from emcluster_dist.types import Transition


@dataclass(frozen=True)
class Episode:
    """The outcome of one episode: undiscounted return, length, and the sums of the update metrics."""

    ret: float
    steps: int
    terminated: bool
    metric_sums: dict[str, float] = field(default_factory=dict)


def run_episode(algo: Algorithm, env: gym.Env, task: int, rng: np.random.Generator,
                *, explore: bool, learn: bool, reseed: bool) -> Episode:
    """One episode from reset to termination or truncation.

    With `reseed`, the environment's own generator is reseeded from `rng`
    (callers do this on an environment's first episode in a unit of work, so
    that the unit is fixed by the caller's stream; later resets continue the
    environment's generator). With `learn`, every transition is handed to
    `algo.update` as it happens (online algorithms).
    """
    obs, _ = env.reset(seed=int(rng.integers(2**31)) if reseed else None)
    total, steps = 0.0, 0
    sums: dict[str, float] = {}
    while True:
        action = algo.act(obs, task, explore, rng)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        total += reward
        steps += 1
        if learn:
            for key, value in algo.update(Transition(obs, action, reward, next_obs, terminated, truncated,
                                                     task)).items():
                sums[key] = sums.get(key, 0.0) + value
        if terminated or truncated:
            return Episode(total, steps, bool(terminated), sums)
        obs = next_obs
