"""The M-step worker: trains one policy for T_M environment steps on its assigned tasks.

A plain class: the runtime wraps it in a Ray actor (one per policy); tests
use it in-process.
"""
from __future__ import annotations

import time

import numpy as np

from emcluster_dist import seeding
from emcluster_dist.algorithms import make_algorithm
from emcluster_dist.config import Config
from emcluster_dist.em import make_sampler, tasks_of
from emcluster_dist.rollout import run_episode
from emcluster_dist.tasks import make_task_set
from emcluster_dist.types import PolicyState, TrainResult


class Learner:
    """One policy, its training environments and its M-step loop."""

    def __init__(self, cfg: Config, policy: int):
        self.cfg, self.policy = cfg, policy
        self.task_set = make_task_set(cfg.tasks)
        self.algo = make_algorithm(cfg.algorithm, self.task_set)
        self.envs: dict = {}

    def train(self, iteration: int, assignment: np.ndarray) -> TrainResult:
        """Whole episodes on tasks drawn from this policy's assigned set until T_M steps are reached.

        The stream is derived from (seed, policy, iteration), so an M-step redone
        after a restart or a resume takes the same episodes.
        """
        start = time.perf_counter()
        rng = seeding.rng(self.cfg.seed, "mstep", self.policy, iteration)
        sampler = make_sampler(self.cfg.em.task_sampling, tasks_of(assignment, self.policy), rng)
        budget = self.cfg.em.steps_per_m_step
        steps, returns, seeded, sums = 0, [], set(), {}
        while steps < budget:
            task = sampler.next_task()
            env = self.envs.get(task)
            if env is None:
                env = self.envs[task] = self.task_set.make_env(task, "train")
            episode = run_episode(self.algo, env, task, rng, explore=True, learn=True, reseed=task not in seeded)
            seeded.add(task)
            sampler.record(task, episode.steps)
            for key, value in episode.metric_sums.items():
                sums[key] = sums.get(key, 0.0) + value
            steps += episode.steps
            returns.append(episode.ret)
        # Online algorithms update once per step: the metrics are per-update means.
        return TrainResult(self.policy, steps, len(returns), float(np.mean(returns)),
                           time.perf_counter() - start, {k: v / steps for k, v in sums.items()})

    def get_state(self) -> PolicyState:
        return self.algo.get_state()

    def set_state(self, state: PolicyState) -> None:
        self.algo.set_state(state)
