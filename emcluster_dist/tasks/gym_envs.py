"""Registered gymnasium environments as tasks, as `gymnasium.make` builds them (stock
BipedalWalker-v3, Pendulum-v1, ...): to run this system against other libraries on their own
environments. The tasks must share one observation and one action space."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import gymnasium as gym

from emcluster_dist.config.fields import ConfigError, bounded, distinct, listed
from emcluster_dist.tasks.base import Mode


@dataclass
class GymTasks:
    """Registered gymnasium environments, one task each (gymnasium.make with its own wrappers and time limit)."""

    kind: Literal["gym"] = "gym"
    envs: list[str] = listed(["BipedalWalker-v3"])
    """Environment ids, one task each, in task order (each at most once)."""
    train_max_steps: int | None = bounded(None, ge=1, le=10**7)
    """Time limit of training episodes; null: the environment's registered limit."""
    eval_max_steps: int | None = bounded(None, ge=1, le=10**7)
    """Time limit of E-step evaluation episodes; null: the environment's registered limit."""

    def check(self) -> None:
        if not self.envs:
            raise ConfigError("tasks.envs: needs at least one environment id")
        distinct("tasks.envs", self.envs)


def _short(pair) -> str:
    """'observation Box(24,), action Box(4,)': a pair of spaces in one line."""
    return ", ".join(f"{what} {type(sp).__name__}{getattr(sp, 'shape', ())}" for what, sp in zip(("observation", "action"), pair))


class FreshOnSeed(gym.Wrapper):
    """A registered environment rebuilt by `make` at every seeded reset, so that an episode started
    from a seed is a function of that seed alone. Some environments keep state across resets that
    their seed does not reach: gymnasium's BipedalWalker reuses one Box2D world, whose broad phase
    orders contacts by the bodies' history, so the same policy and seed scored differently after a
    resume (the evaluator had played other episodes before). Unseeded resets (later training
    episodes of an M-step) continue the environment as it is."""

    def __init__(self, make):
        self._build = make
        super().__init__(make())

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.env.close()
            self.env = self._build()
        return self.env.reset(seed=seed, options=options)


class GymTaskSet:
    """One task per environment id, in config order."""

    kind = "gym"
    envs_per_actor = 8         # runtime.envs_per_actor's default

    def __init__(self, cfg: GymTasks):
        self.cfg = cfg
        self.names = tuple(cfg.envs)
        spaces_ = []
        for i, env_id in enumerate(cfg.envs):
            try:
                env = gym.make(env_id)
            except gym.error.Error as e:
                raise ConfigError(f"tasks.envs[{i}]: {str(e).splitlines()[0]}") from None
            spaces_.append((env.observation_space, env.action_space))
            env.close()
        for i, pair in enumerate(spaces_[1:], 1):
            if pair != spaces_[0]:
                raise ConfigError(f"tasks.envs[{i}]: {cfg.envs[i]}'s spaces ({_short(pair)}) differ from "
                                  f"{cfg.envs[0]}'s ({_short(spaces_[0])}); the tasks must share them")
        self.observation_space, self.action_space = spaces_[0]

    def make_env(self, task: int, mode: Mode, render_mode: str | None = None) -> gym.Env:
        limit = self.cfg.train_max_steps if mode == "train" else self.cfg.eval_max_steps
        extra = {} if limit is None else {"max_episode_steps": limit}
        return FreshOnSeed(lambda: gym.make(self.cfg.envs[task], render_mode=render_mode, **extra))

    def describe(self, task: int) -> str:
        return f"gymnasium's {self.cfg.envs[task]}, as gymnasium.make builds it"

    def true_clusters(self) -> list[int] | None:
        return None

    def optimal_return(self, task: int) -> float | None:
        return None
