"""Judging a found clustering against a task set's known grouping (numpy only)."""
from __future__ import annotations

import numpy as np


def partition(labels) -> set[frozenset[int]]:
    """The groups of task indices that share a label."""
    labels = np.asarray(labels)
    return {frozenset(np.flatnonzero(labels == v).tolist()) for v in np.unique(labels)}


def is_exact(assignment, true_labels) -> bool:
    """The assignment's clusters are exactly the true groups (policy labels do not matter)."""
    return partition(assignment) == partition(true_labels)


def is_pure(assignment, true_labels) -> bool:
    """No policy holds tasks from two true groups (a true group may be split over policies)."""
    true_labels = np.asarray(true_labels)
    return all(len(set(true_labels[list(g)])) == 1 for g in partition(assignment))
