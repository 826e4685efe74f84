"""Workers in the calling process, one after another: the same Evaluator and Learner
classes the Ray actors wrap. For tests, `emcluster eval` and debugging; runs use Ray."""
from __future__ import annotations

import copy
from itertools import groupby

import numpy as np

from emcluster_dist.config import Config
from emcluster_dist.evaluator import Evaluator
from emcluster_dist.learner import Learner
from emcluster_dist.types import EvalRequest, EvalResult, Plan, PolicyState, TrainResult


class InlineWorkers:
    def __init__(self, cfg: Config, n_policies: int):
        self.learners = [Learner(cfg, i) for i in range(n_policies)]
        self.evaluator = Evaluator(cfg)

    # one process: the driver runs an overlapped E-step before its M-step, not beside it
    concurrent = False

    def snapshot(self) -> list[PolicyState]:
        return self.get_states()

    def evaluate(self, iteration: int, pairs: list[tuple[int, int]],
                 request: EvalRequest | None = None, snapshot: list[PolicyState] | None = None) -> list[EvalResult]:
        out: list[EvalResult] = []
        for policy, group in groupby(pairs, key=lambda pair: pair[0]):
            state = snapshot[policy] if snapshot is not None else self.learners[policy].get_state()
            out += self.evaluator.evaluate(iteration, policy, state, [t for _, t in group], request)
        return out

    def train(self, iteration: int, plan: Plan | np.ndarray, policies: list[int] | None = None) -> list[TrainResult]:
        """The M-steps of `policies` (default all), one after another."""
        chosen = range(len(self.learners)) if policies is None else policies
        return [self.learners[p].train(iteration, plan) for p in chosen]

    def get_states(self) -> list[PolicyState]:
        return [learner.get_state() for learner in self.learners]

    def set_states(self, states: list[PolicyState]) -> None:
        for learner, state in zip(self.learners, states, strict=True):
            learner.set_state(state)

    def copy_policy(self, src: int, dst: int) -> None:
        """Policy `dst` becomes a copy of policy `src` (em.n_policies grow: a child from its parent): its
        state and, where it has one, its replay (a deep copy: the two then fill theirs apart)."""
        self.learners[dst].set_state(self.learners[src].get_state())
        if self.learners[src].replay is not None:
            self.learners[dst].load_replay(copy.deepcopy(self.learners[src].dump_replay()))

    def close(self) -> None:
        pass
