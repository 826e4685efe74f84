"""Task sets: a registry from `tasks.kind` to the class that builds the tasks."""
from __future__ import annotations

from typing import TYPE_CHECKING

from emcluster_dist.tasks.atari import AtariTaskSet
from emcluster_dist.tasks.base import Mode, TaskSet
from emcluster_dist.tasks.bipedal import BipedalLegsTaskSet, BipedalTrackTaskSet
from emcluster_dist.tasks.chain import ChainTaskSet
from emcluster_dist.tasks.corner_grid import CornerGridTaskSet
from emcluster_dist.tasks.gym_envs import GymTaskSet
from emcluster_dist.tasks.minatar import MinAtarTaskSet
from emcluster_dist.tasks.pendulum import PendulumTaskSet

if TYPE_CHECKING:
    from emcluster_dist.config import Config, TaskConfig

TASK_SETS = {"chain": ChainTaskSet, "corner_grid": CornerGridTaskSet, "pendulum": PendulumTaskSet,
             "atari": AtariTaskSet, "bipedal_track": BipedalTrackTaskSet, "bipedal_legs": BipedalLegsTaskSet,
             "minatar": MinAtarTaskSet, "gym": GymTaskSet}


def make_task_set(cfg: TaskConfig) -> TaskSet:
    """The task set named by `cfg.kind`, built from its config section."""
    return TASK_SETS[cfg.kind](cfg)


def envs_per_actor(cfg: Config) -> int:
    """Environments an evaluator steps at once: runtime.envs_per_actor, or the task set's own default."""
    return cfg.runtime.envs_per_actor or TASK_SETS[cfg.tasks.kind].envs_per_actor


__all__ = ["TASK_SETS", "Mode", "TaskSet", "envs_per_actor", "make_task_set"]
