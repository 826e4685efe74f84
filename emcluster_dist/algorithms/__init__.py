"""Algorithms: a registry from `algorithm.kind` to the class implementing it."""
from __future__ import annotations

from emcluster_dist.algorithms.base import Algorithm, IncompatibleTasks
from emcluster_dist.algorithms.tabular_q import TabularQ
from emcluster_dist.config import AlgorithmConfig

ALGORITHMS = {"tabular_q": TabularQ}


def make_algorithm(cfg: AlgorithmConfig, task_set) -> Algorithm:
    """A fresh policy of kind `cfg.kind` for `task_set`'s spaces; raises IncompatibleTasks if it cannot act there."""
    return ALGORITHMS[cfg.kind](cfg, task_set.observation_space, task_set.action_space, len(task_set.names))


__all__ = ["ALGORITHMS", "Algorithm", "IncompatibleTasks", "make_algorithm"]
