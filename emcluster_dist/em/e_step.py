"""E-step: assign every task to the policy that scores best on it (numpy only)."""
from __future__ import annotations

import numpy as np


def assign(returns: np.ndarray) -> np.ndarray:
    """Best policy per task from a (n_policies, n_tasks) matrix of mean returns.

    Ties go to the lowest policy index (np.argmax takes the first maximum, as
    the reference code does). Pairs that were not evaluated are NaN and never
    win; a task with no evaluated pair is an error.
    """
    returns = np.asarray(returns, dtype=float)
    if returns.ndim != 2:
        raise ValueError(f"returns must be (n_policies, n_tasks), got shape {returns.shape}")
    missing = np.isnan(returns).all(axis=0)
    if missing.any():
        raise ValueError(f"task {int(np.flatnonzero(missing)[0])} has no evaluated policy")
    return np.argmax(np.where(np.isnan(returns), -np.inf, returns), axis=0).astype(np.int64)


def task_weights(assignment: np.ndarray, n_policies: int) -> np.ndarray:
    """(n_policies, n_tasks) sampling distributions: uniform over each policy's `tasks_of`.

    The same rule the learners sample by, as a matrix (for reports and tests).
    """
    n_tasks = np.asarray(assignment).size
    weights = np.zeros((n_policies, n_tasks))
    for policy in range(n_policies):
        tasks = tasks_of(assignment, policy)
        weights[policy, tasks] = 1.0 / tasks.size
    return weights


def tasks_of(assignment: np.ndarray, policy: int) -> np.ndarray:
    """The tasks `policy` trains on: its assigned tasks, or all tasks if it won none.

    A policy that wins no task trains uniformly on all tasks (paper section 4),
    so it is never idle and keeps exploring possible clusters.
    """
    assignment = np.asarray(assignment)
    mine = np.flatnonzero(assignment == policy)
    return mine if mine.size else np.arange(assignment.size)


def live_policies(returns: np.ndarray) -> int:
    """Policies scored in an E-step: with em.n_policies auto, the ones not retired (PPT scores each once)."""
    return int((~np.isnan(np.asarray(returns, dtype=float))).any(axis=1).sum())
