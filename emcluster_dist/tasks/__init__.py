"""Task sets: a registry from `tasks.kind` to the class that builds the tasks."""
from __future__ import annotations

from emcluster_dist.config import TaskConfig
from emcluster_dist.tasks.atari import AtariTaskSet
from emcluster_dist.tasks.base import Mode, TaskSet
from emcluster_dist.tasks.bipedal import BipedalLegsTaskSet, BipedalTrackTaskSet
from emcluster_dist.tasks.chain import ChainTaskSet
from emcluster_dist.tasks.corner_grid import CornerGridTaskSet
from emcluster_dist.tasks.pendulum import PendulumTaskSet

TASK_SETS = {"chain": ChainTaskSet, "corner_grid": CornerGridTaskSet, "pendulum": PendulumTaskSet,
             "atari": AtariTaskSet, "bipedal_track": BipedalTrackTaskSet, "bipedal_legs": BipedalLegsTaskSet}


def make_task_set(cfg: TaskConfig) -> TaskSet:
    """The task set named by `cfg.kind`, built from its config section."""
    return TASK_SETS[cfg.kind](cfg)


__all__ = ["TASK_SETS", "Mode", "TaskSet", "make_task_set"]
