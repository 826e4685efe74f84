"""Normalised scores of the task sets that have reference scores, by `tasks.kind`: Atari's
human-normalised score (tasks/atari_scores.py) and MinAtar's DQN-normalised one (tasks/minatar.py).
The observer reports them beside the raw returns: TensorBoard `eval/<tag>/<task>`, `eval/<tag>_mean`,
`eval/<tag>_median`; the summary's `<key>` (per task), `<tag>_mean`, `<tag>_median`."""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class Normaliser:
    tag: str                                   # TensorBoard and summary prefix: hns, dqnns
    key: str                                   # the summary's per-task mapping: human_normalised, ...
    words: str                                 # what the console calls it
    score: Callable[[str, float], float | None]  # (task name, raw return) -> normalised, or None without a reference


_WHERE = {"atari": ("hns", "human_normalised", "human-normalised score", "emcluster_dist.tasks.atari_scores:human_normalised"),
          "minatar": ("dqnns", "dqn_normalised", "DQN-normalised score (MinAtar paper, 1M frames)",
                      "emcluster_dist.tasks.minatar:dqn_normalised")}


def normaliser(kind: str) -> Normaliser | None:
    """The normalised score of task set `kind`, or None where it has no reference scores."""
    if kind not in _WHERE:
        return None
    tag, key, words, where = _WHERE[kind]
    module, _, name = where.partition(":")
    return Normaliser(tag, key, words, getattr(importlib.import_module(module), name))
