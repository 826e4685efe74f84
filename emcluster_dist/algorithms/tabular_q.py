"""Tabular Q-learning with epsilon-greedy exploration (paper A.1; reference section 4).

Q <- (1 - alpha) Q + alpha (r + gamma max_a' Q(s', a')), never bootstrapping
on termination; on truncation only with `bootstrap_truncated` (see the config). epsilon_t = epsilon0 (1 - decay)^t with t
the policy's cumulative training steps (the reference code's schedule; the
paper writes epsilon0^(gamma_e^t), which rises towards 1 and cannot be meant).
Greedy ties are broken uniformly at random, so an untrained table acts as a
random walk.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from gymnasium import spaces

from emcluster_dist.algorithms.base import IncompatibleTasks
from emcluster_dist.config.fields import bounded
from emcluster_dist.types import PolicyState, Transition


@dataclass
class TabularQConfig:
    """Tabular Q-learning with epsilon-greedy exploration (paper A.1; reference section 4)."""

    kind: Literal["tabular_q"] = "tabular_q"
    alpha: float = bounded(0.2, gt=0.0, le=1.0)
    """Learning rate."""
    gamma: float = bounded(0.9, ge=0.0, le=1.0)
    """Discount factor."""
    epsilon0: float = bounded(0.2, ge=0.0, le=1.0)
    """Initial exploration rate."""
    epsilon_decay: float = bounded(1e-6, ge=0.0, lt=1.0)
    """epsilon_t = epsilon0 * (1 - epsilon_decay) ** t, t = the policy's cumulative training steps."""
    bootstrap_truncated: bool = True
    """Bootstrap from the next state when an episode is cut by its time limit (the correct target). false treats the time limit as terminal, as the reference code did."""


def greedy_action(row: list[float], rng: np.random.Generator) -> int:
    """argmax of `row`, ties broken uniformly at random."""
    top = max(row)
    best = [a for a, v in enumerate(row) if v == top]
    return best[0] if len(best) == 1 else best[int(rng.integers(len(best)))]


class TabularQ:
    """One Q-table over (state, action); the task id is not part of the state.

    The table is a list of Python lists: for a few actions, plain floats are
    about twice as fast per step as numpy rows (docs/results.md). It is a
    numpy array in the state record.
    """

    uses_replay = False
    replay_kind = None

    def __init__(self, cfg: TabularQConfig, observation_space: spaces.Space,
                 action_space: spaces.Space, n_tasks: int, seed: int = 0, device: str = "cpu"):
        # `device` is part of the constructor interface; a table lives in host memory.
        if not isinstance(observation_space, spaces.Discrete) or not isinstance(action_space, spaces.Discrete):
            raise IncompatibleTasks("tabular_q needs discrete observations and actions, "
                                    f"got {type(observation_space).__name__} / {type(action_space).__name__}")
        self.cfg = cfg
        self.n_actions = int(action_space.n)
        self.q = [[0.0] * self.n_actions for _ in range(int(observation_space.n))]
        self.steps = 0

    def epsilon(self) -> float:
        return self.cfg.epsilon0 * (1.0 - self.cfg.epsilon_decay) ** self.steps

    def act(self, obs: int, task: int, explore: bool, rng: np.random.Generator) -> int:
        if explore and rng.random() < self.epsilon():
            return int(rng.integers(self.n_actions))
        return greedy_action(self.q[obs], rng)

    def act_batch(self, obs: np.ndarray, tasks: np.ndarray, explore: bool, rng: np.random.Generator) -> np.ndarray:
        """`act` row by row: a table lookup per row costs less than any numpy batching of it."""
        return np.array([self.act(int(o), int(t), explore, rng) for o, t in zip(obs, tasks)], np.int64)

    def update(self, t: Transition) -> dict[str, float]:
        final = t.terminated or (t.truncated and not self.cfg.bootstrap_truncated)
        target = t.reward if final else t.reward + self.cfg.gamma * max(self.q[t.next_obs])
        row = self.q[t.obs]
        td = target - row[t.action]
        row[t.action] += self.cfg.alpha * td
        self.steps += 1
        return {"abs_td_error": abs(td)}

    def get_state(self) -> PolicyState:
        return PolicyState(arrays={"q": np.array(self.q)}, counters={"steps": self.steps})

    def set_state(self, state: PolicyState) -> None:
        q = state.arrays["q"]
        shape = (len(self.q), self.n_actions)
        if q.shape != shape:
            raise ValueError(f"Q-table of shape {q.shape} does not fit this task set's {shape}")
        self.q = np.asarray(q, dtype=float).tolist()
        self.steps = int(state.counters["steps"])
