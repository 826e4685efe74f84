"""The algorithm interface: small enough for tabular Q, TD3 and IQN alike.

Pure math: no Ray, no files, no logging. Metrics are returned, not written.
"""
from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from emcluster_dist.types import PolicyState, Transition


class Algorithm(Protocol):
    """One policy and how it learns.

    The loop it serves (the learner's M-step; the evaluator calls only `act`
    with explore=False):

        algo.set_state(state)                        # from a checkpoint or the object store
        a = algo.act(obs, task, explore=True, rng=rng)
        obs2, r, terminated, truncated, _ = env.step(a)
        metrics = algo.update(Transition(obs, a, r, obs2, terminated, truncated, task))
        state = algo.get_state()                     # shipped to evaluators, checkpointed

    Online algorithms (tabular Q) learn from each transition as it comes;
    replay-based ones learn from sampled batches of them.
    """

    def act(self, obs: Any, task: int, explore: bool, rng: np.random.Generator) -> Any:
        """An action for `obs` on `task`; greedy when `explore` is False."""
        ...

    def update(self, transition: Transition) -> dict[str, float]:
        """Learn from one transition; returns scalar metrics (may be empty)."""
        ...

    def get_state(self) -> PolicyState:
        """Parameters and counters, as a record that can be saved without pickle."""
        ...

    def set_state(self, state: PolicyState) -> None:
        """Replace parameters and counters with `state`."""
        ...


class IncompatibleTasks(ValueError):
    """The algorithm cannot act in the task set's spaces."""
