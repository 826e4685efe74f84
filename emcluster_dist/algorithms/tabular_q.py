"""Tabular Q-learning with epsilon-greedy exploration (paper A.1; reference section 4).

Q <- (1 - alpha) Q + alpha (r + gamma max_a' Q(s', a')), never bootstrapping
on termination; on truncation only with `bootstrap_truncated` (see the config). epsilon_t = epsilon0 (1 - decay)^t with t
the policy's cumulative training steps (the reference code's schedule; the
paper writes epsilon0^(gamma_e^t), which rises towards 1 and cannot be meant).
Greedy ties are broken uniformly at random, so an untrained table acts as a
random walk.
"""
from __future__ import annotations

import numpy as np
from gymnasium import spaces

from emcluster_dist.algorithms.base import IncompatibleTasks
from emcluster_dist.config import TabularQConfig
from emcluster_dist.types import PolicyState, Transition


def greedy_action(row: np.ndarray, rng: np.random.Generator) -> int:
    """argmax of `row`, ties broken uniformly at random."""
    best = np.flatnonzero(row == row.max())
    return int(best[0]) if best.size == 1 else int(best[rng.integers(best.size)])


class TabularQ:
    """One Q-table over (state, action); the task id is not part of the state."""

    def __init__(self, cfg: TabularQConfig, observation_space: spaces.Space,
                 action_space: spaces.Space, n_tasks: int):
        if not isinstance(observation_space, spaces.Discrete) or not isinstance(action_space, spaces.Discrete):
            raise IncompatibleTasks("tabular_q needs discrete observations and actions, "
                                    f"got {type(observation_space).__name__} / {type(action_space).__name__}")
        self.cfg = cfg
        self.q = np.zeros((int(observation_space.n), int(action_space.n)))
        self.steps = 0

    def epsilon(self) -> float:
        return self.cfg.epsilon0 * (1.0 - self.cfg.epsilon_decay) ** self.steps

    def act(self, obs: int, task: int, explore: bool, rng: np.random.Generator) -> int:
        if explore and rng.random() < self.epsilon():
            return int(rng.integers(self.q.shape[1]))
        return greedy_action(self.q[obs], rng)

    def update(self, t: Transition) -> dict[str, float]:
        target = t.reward if (t.terminated or (t.truncated and not self.cfg.bootstrap_truncated)) else t.reward + self.cfg.gamma * self.q[t.next_obs].max()
        td = target - self.q[t.obs, t.action]
        self.q[t.obs, t.action] += self.cfg.alpha * td
        self.steps += 1
        return {"td_error": float(td)}

    def get_state(self) -> PolicyState:
        return PolicyState(arrays={"q": self.q.copy()}, counters={"steps": self.steps})

    def set_state(self, state: PolicyState) -> None:
        q = state.arrays["q"]
        if q.shape != self.q.shape:
            raise ValueError(f"Q-table of shape {q.shape} does not fit this task set's {self.q.shape}")
        self.q = np.array(q, dtype=float)
        self.steps = int(state.counters["steps"])
