"""What every task set provides: named tasks, each a gymnasium environment."""
from __future__ import annotations

from typing import Literal, Protocol

import gymnasium as gym

Mode = Literal["train", "eval"]


class TaskSet(Protocol):
    """A fixed, ordered list of tasks sharing observation and action spaces.

    Used as:
        for task in range(len(task_set.names)):
            env = task_set.make_env(task, "train")   # or "eval": the E-step's time limit
            obs, info = env.reset(seed=...)
    """

    kind: str
    names: tuple[str, ...]
    observation_space: gym.Space
    action_space: gym.Space

    def make_env(self, task: int, mode: Mode) -> gym.Env:
        """A fresh environment for `task`; `mode` picks the training or evaluation time limit."""
        ...

    def describe(self, task: int) -> str:
        """One line saying what `task` asks for."""
        ...

    def true_clusters(self) -> list[int] | None:
        """The grouping the task set was built with (a label per task), for judging a clustering; None if none."""
        ...

    def optimal_return(self, task: int) -> float | None:
        """The best achievable E-step return on `task` (see `optimal_return` below); None if unknown."""
        ...


def optimal_return(step, start, n_actions: int, horizon: int) -> float:
    """The best return among the shortest paths to the goal: the optimum the paper and the reference code report.

    `step(state, action) -> (next_state, reward, terminated)` is a deterministic
    model. Finds the fewest steps h <= horizon that can terminate, then the
    highest undiscounted return of the trajectories that terminate within h
    steps (12.785 for the corner goal (0, 0) of the 7x7 grid; 19.05 for the chain with k = 2).
    A policy that dawdles to collect dense rewards can beat this within the
    time limit; a discounted learner does not prefer to, so this is the target.
    Returns -inf if no trajectory terminates within `horizon`.
    """
    memo: dict[tuple, float] = {}

    def best(state, left: int) -> float:
        # Highest return of trajectories from `state` that terminate within `left` steps.
        if left == 0:
            return float("-inf")
        key = (state, left)
        if key not in memo:
            values = []
            for a in range(n_actions):
                nxt, r, term = step(state, a)
                values.append(r if term else r + best(nxt, left - 1))
            memo[key] = max(values)
        return memo[key]

    for h in range(1, horizon + 1):
        value = best(start, h)
        if value != float("-inf"):
            return value
    return float("-inf")
