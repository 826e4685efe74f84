"""Algorithms: a registry from `algorithm.kind` to the class implementing it.

torch is imported only when a torch algorithm is built, so tabular runs never load it.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from emcluster_dist.algorithms.base import Algorithm, IncompatibleTasks, OnlineAlgorithm, ReplayAlgorithm
from emcluster_dist.algorithms.tabular_q import TabularQ

if TYPE_CHECKING:
    from emcluster_dist.config import AlgorithmConfig


# kind -> "module:Class", imported on first use.
ALGORITHMS = {"tabular_q": "emcluster_dist.algorithms.tabular_q:TabularQ",
              "td3": "emcluster_dist.algorithms.td3:TD3",
              "multihead_td3": "emcluster_dist.algorithms.multitask_td3:MultiHeadTD3",
              "pcgrad_td3": "emcluster_dist.algorithms.multitask_td3:PCGradTD3",
              "iqn": "emcluster_dist.algorithms.iqn:IQN"}


def algorithm_class(kind: str) -> type:
    module, _, name = ALGORITHMS[kind].partition(":")
    return getattr(importlib.import_module(module), name)


def make_algorithm(cfg: AlgorithmConfig, task_set, seed: int = 0, device: str = "cpu",
                   inference_dtype: str = "float32") -> Algorithm:
    """A fresh policy of kind `cfg.kind` for `task_set`'s spaces, its initial weights drawn from `seed`,
    computing on `device` (torch algorithms; "cuda" on a GPU learner), acting in `inference_dtype`
    (runtime.inference_dtype; torch algorithms only, a table has no precision to choose).

    Raises IncompatibleTasks if it cannot act in those spaces.
    """
    cls = algorithm_class(cfg.kind)
    extra = {}
    if cls.replay_kind == "frames":     # a head per game: each game's own action count
        extra["action_counts"] = getattr(task_set, "action_counts", None)
    algo = cls(cfg, task_set.observation_space, task_set.action_space, len(task_set.names), seed, device, **extra)
    if hasattr(algo, "inference_dtype"):
        algo.inference_dtype = inference_dtype
    return algo


__all__ = ["ALGORITHMS", "Algorithm", "IncompatibleTasks", "OnlineAlgorithm", "ReplayAlgorithm", "TabularQ",
           "algorithm_class", "make_algorithm"]
