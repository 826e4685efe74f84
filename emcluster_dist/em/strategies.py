"""EM and its baselines as assignment rules, all run by the same loop (numpy only).

A strategy says how many policies there are, which (policy, task) pairs the
E-step scores, and how the scores become an assignment (policy index per task).
"""
from __future__ import annotations

from typing import Protocol

import numpy as np

from emcluster_dist.em.auto_n import LivePolicies, assign_auto
from emcluster_dist.em.e_step import assign
from emcluster_dist.em.grow import Growth, Split


class Strategy(Protocol):
    """Used by the driver each iteration:
        pairs = s.pairs();  returns = evaluate(pairs);  assignment = s.assign(returns)
        s.observe(returns, assignment)                    # the reported returns (racing: unmasked)
        trained = train(plan, s.live_policies())          # None: every policy
    and once, before a resumed run goes on: s.restore(the assignments and returns of the E-steps
    done). `assign` keeps no state; `observe` is where a strategy's state moves on.
    """

    name: str
    n_policies: int
    n_tasks: int

    def pairs(self) -> list[tuple[int, int]]: ...

    def assign(self, returns: np.ndarray) -> np.ndarray: ...

    def observe(self, returns: np.ndarray, assignment: np.ndarray) -> None: ...

    def live_policies(self) -> list[int] | None: ...

    def restore(self, assignments: list[np.ndarray], returns: list[np.ndarray]) -> None: ...


class _EveryPolicy:
    """A strategy whose policies all train at every M-step and that keeps no state between E-steps."""

    def observe(self, returns: np.ndarray, assignment: np.ndarray) -> None:
        pass

    def live_policies(self) -> list[int] | None:
        return None

    def restore(self, assignments: list[np.ndarray], returns: list[np.ndarray]) -> None:
        pass


def _all_pairs(n_policies: int, n_tasks: int) -> list[tuple[int, int]]:
    return [(p, t) for p in range(n_policies) for t in range(n_tasks)]


class EMStrategy(_EveryPolicy):
    """The paper's method: every task goes to its best policy at every E-step."""

    name = "em"

    def __init__(self, n_policies: int, n_tasks: int, rng: np.random.Generator):
        self.n_policies, self.n_tasks = n_policies, n_tasks

    def pairs(self) -> list[tuple[int, int]]:
        return _all_pairs(self.n_policies, self.n_tasks)

    def assign(self, returns: np.ndarray) -> np.ndarray:
        return assign(returns)


class AutoEMStrategy:
    """EM with an automatic number of policies (em/auto_n.py): it starts with `max_policies`; near-ties
    join the largest cluster, a policy idle for `retire_after` E-steps in a row retires, and a merge
    trial suspends the smallest cluster's policy to see whether the others can hold its tasks. A
    retired or suspended policy is neither scored nor trained. The state follows from the E-steps'
    assignments and reported returns alone, so a resumed run rebuilds it from its checkpoint's
    (`restore`)."""

    name = "em"

    def __init__(self, max_policies: int, n_tasks: int, tolerance: float, retire_after: int, warmup: int,
                 trial: int = 0):
        self.n_policies, self.n_tasks, self.tolerance = max_policies, n_tasks, tolerance
        self.retire_after, self.warmup, self.trial = retire_after, warmup, trial
        self.state = self._fresh()

    def _fresh(self) -> LivePolicies:
        return LivePolicies(self.n_policies, self.retire_after, self.warmup, self.trial, self.tolerance)

    def live_policies(self) -> list[int]:
        """The policies the next M-step trains."""
        return [int(p) for p in np.flatnonzero(self.state.trained)]

    def pairs(self) -> list[tuple[int, int]]:
        return [(int(p), t) for p in np.flatnonzero(self.state.scored) for t in range(self.n_tasks)]

    def assign(self, returns: np.ndarray) -> np.ndarray:
        return assign_auto(returns, self.state.scored, self.tolerance)

    def observe(self, returns: np.ndarray, assignment: np.ndarray) -> None:
        self.state.update(assignment, returns)

    def restore(self, assignments: list[np.ndarray], returns: list[np.ndarray]) -> None:
        """The state after the E-steps whose assignments and returns these are."""
        self.state = self._fresh()
        for assignment, scores in zip(assignments, returns):
            self.state.update(assignment, scores)


class GrowStrategy:
    """EM that grows its policies from one (em/grow.py): a policy whose tasks' returns spread apart
    is tried as two children, copies of it trained apart beside it, and replaced by them when they
    gain on its cluster, kept otherwise. Only live policies are scored and trained. Each E-step's
    events (splits started and judged) wait in `events` for the driver, which copies the children's
    states from their parent before the M-step and reports them; the state follows from the E-steps'
    returns alone (`restore`)."""

    name = "em"

    def __init__(self, max_policies: int, n_tasks: int, warmup: int, trial: int, gain_needed: float,
                 tolerance: float, iterations: int):
        self.n_policies, self.n_tasks = max_policies, n_tasks
        self.args = (warmup, trial, gain_needed, tolerance, iterations + 1)
        self.state = self._fresh()
        self.events: list[Split] = []

    def _fresh(self) -> Growth:
        warmup, trial, gain_needed, tolerance, last = self.args
        return Growth(self.n_policies, warmup, trial, gain_needed, tolerance, last)

    def live_policies(self) -> list[int]:
        return [int(p) for p in np.flatnonzero(self.state.live)]

    def pairs(self) -> list[tuple[int, int]]:
        return [(p, t) for p in self.live_policies() for t in range(self.n_tasks)]

    def assign(self, returns: np.ndarray) -> np.ndarray:
        return self.state.assignment(returns)

    def observe(self, returns: np.ndarray, assignment: np.ndarray) -> None:
        self.events += self.state.update(returns, self.state.e_steps)

    def take_events(self) -> list[Split]:
        """The events since the last call (the driver's: a split's children are copied from their parent)."""
        events, self.events = self.events, []
        return events

    def training_sets(self) -> dict[int, np.ndarray] | None:
        """The tasks each policy of a split on trial trains on in the next M-step (None: the assignment's)."""
        return self.state.training_sets()

    def restore(self, assignments: list[np.ndarray], returns: list[np.ndarray]) -> None:
        """The state after the E-steps whose assignments and returns these are (their events were
        reported when they happened; the copies they made are in the checkpointed states)."""
        self.state = self._fresh()
        for scores in returns:
            self.state.update(scores, self.state.e_steps)
        self.events = []


class SinglePolicy(_EveryPolicy):
    """SP: one policy trained on all tasks."""

    name = "single"

    def __init__(self, n_policies: int, n_tasks: int, rng: np.random.Generator):
        self.n_policies, self.n_tasks = 1, n_tasks

    def pairs(self) -> list[tuple[int, int]]:
        return _all_pairs(1, self.n_tasks)

    def assign(self, returns: np.ndarray) -> np.ndarray:
        return np.zeros(self.n_tasks, dtype=np.int64)


class PolicyPerTask(_EveryPolicy):
    """PPT: policy i trains on task i only.

    Scores only the diagonal pairs: the baseline evaluates each policy on the
    task it was trained on (paper section 5). The reference code's tabular
    runs scored all n_tasks^2 pairs and used only these; its Atari PPT scored
    only the diagonal, as here.
    """

    name = "per_task"

    def __init__(self, n_policies: int, n_tasks: int, rng: np.random.Generator):
        self.n_policies, self.n_tasks = n_tasks, n_tasks

    def pairs(self) -> list[tuple[int, int]]:
        return [(t, t) for t in range(self.n_tasks)]

    def assign(self, returns: np.ndarray) -> np.ndarray:
        return np.arange(self.n_tasks, dtype=np.int64)


def random_partition(n_policies: int, n_tasks: int, rng: np.random.Generator) -> np.ndarray:
    """The ablation's fixed partition, drawn as the reference code does.

    Task indices are padded with blanks up to a multiple of n_policies, shuffled
    into an n_policies x ceil(n_tasks / n_policies) table and the blanks
    dropped; row i holds policy i's tasks, so clusters are nearly equal in size.
    A policy left with only blanks trains on all tasks.
    """
    width = -(-n_tasks // n_policies)
    slots = rng.permutation(n_policies * width).reshape(n_policies, width)
    assignment = np.empty(n_tasks, dtype=np.int64)
    for policy, row in enumerate(slots):
        for slot in row:
            if slot < n_tasks:
                assignment[slot] = policy
    return assignment


class RandomFixed(_EveryPolicy):
    """The ablation: one random partition drawn at the start and kept."""

    name = "random_fixed"

    def __init__(self, n_policies: int, n_tasks: int, rng: np.random.Generator):
        self.n_policies, self.n_tasks = n_policies, n_tasks
        self.partition = random_partition(n_policies, n_tasks, rng)

    def pairs(self) -> list[tuple[int, int]]:
        return _all_pairs(self.n_policies, self.n_tasks)

    def assign(self, returns: np.ndarray) -> np.ndarray:
        return self.partition.copy()


STRATEGIES = {"em": EMStrategy, "single": SinglePolicy, "per_task": PolicyPerTask,
              "random_fixed": RandomFixed}


def make_strategy(name: str, n_policies: int, n_tasks: int, rng: np.random.Generator) -> Strategy:
    """The strategy called `name`; `rng` is used only by random_fixed, to draw its partition."""
    return STRATEGIES[name](n_policies, n_tasks, rng)
