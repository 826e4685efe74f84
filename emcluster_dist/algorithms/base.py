"""The algorithm interface: small enough for tabular Q, TD3 and IQN alike.

Pure math: no Ray, no files, no logging. Metrics are returned, not written.
"""
from __future__ import annotations

from typing import Any, Literal, Protocol

import numpy as np

from emcluster_dist.types import PolicyState, Transition, TransitionBatch


class Algorithm(Protocol):
    """One policy: acting, and a state record. How it learns is one of the two protocols below.

    The evaluator's loop:
        algo.set_state(state)                        # from the object store or a checkpoint
        a = algo.act(obs, task, explore=False, rng=rng)
    """

    uses_replay: bool
    # what its replay stores (learner.replay_spec): one ring of transitions, a ring per task (an update
    # takes every task's rows), stacked frames with a ring per game; None: it learns online
    replay_kind: Literal["ring", "ring_per_task", "frames"] | None

    def act(self, obs: Any, task: int, explore: bool, rng: np.random.Generator) -> Any:
        """An action for `obs` on `task`; greedy when `explore` is False."""
        ...

    def get_state(self) -> PolicyState:
        """Parameters and counters, as a record that can be saved without pickle."""
        ...

    def set_state(self, state: PolicyState) -> None:
        """Replace parameters and counters with `state`."""
        ...


class OnlineAlgorithm(Algorithm, Protocol):
    """Learns from each transition as it comes (tabular Q). The learner's loop:

        a = algo.act(obs, task, explore=True, rng=rng)
        obs2, r, terminated, truncated, _ = env.step(a)
        metrics = algo.update(Transition(obs, a, r, obs2, terminated, truncated, task))
    """

    def update(self, transition: Transition) -> dict[str, float]:
        """Learn from one transition; returns scalar metrics (may be empty)."""
        ...


class ReplayAlgorithm(Algorithm, Protocol):
    """Learns from replay batches (TD3). The learner's loop:

        a = algo.act(obs, task, explore=True, rng=rng)
        obs2, r, terminated, truncated, _ = env.step(a)
        replay.add(...)
        for _ in range(algo.on_env_step()):          # warm-up and update_rate decide how many
            metrics = algo.learn(replay.sample(algo.batch_size, rng, task), rng)
    """

    batch_size: int

    def on_env_step(self) -> int:
        """Count one environment step; return how many updates are due now."""
        ...

    def learn(self, batch: TransitionBatch, rng: np.random.Generator) -> dict[str, float]:
        """One gradient update from `batch`; returns scalar metrics."""
        ...

    def make_optimizers(self) -> None:
        """Make the optimizers now: a learner does as it starts (acting actors never make them)."""
        ...

    def warm_again(self) -> int:
        """Warm up again from the current step, as a fresh policy does (its replay was found empty
        though it has trained); returns the warm-up's steps. The counters record it."""
        ...

    def acting_state(self) -> PolicyState:
        """The part of the state acting needs (weights and counters), smaller than get_state: what
        collector actors pull (runtime.collectors)."""
        ...

    def load_acting_state(self, state: PolicyState) -> None:
        """Load an `acting_state` record; what it does not hold is left as it is."""
        ...


class IncompatibleTasks(ValueError):
    """The algorithm cannot act in the task set's spaces."""
