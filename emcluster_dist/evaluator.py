"""The E-step worker: scores one policy on a list of tasks (greedy, mean return over k episodes).

A plain class: the runtime wraps it in a Ray actor; tests and `emcluster eval`
use it in-process.
"""
from __future__ import annotations

import math

from emcluster_dist import seeding
from emcluster_dist.algorithms import make_algorithm
from emcluster_dist.config import Config
from emcluster_dist.rollout import run_episode
from emcluster_dist.tasks import make_task_set
from emcluster_dist.types import EvalResult, NonFinite, PolicyState


class Evaluator:
    """Holds one environment per task and one policy shell that each call loads a state into.

    Each (iteration, policy, task) pair draws from its own derived stream, so a
    score does not depend on which evaluator computes it or how often it is
    retried.
    """

    def __init__(self, cfg: Config):
        self.seed = cfg.seed
        self.episodes = cfg.em.eval_episodes
        self.step_budget = cfg.em.eval_steps
        self.stop_on_nonfinite = cfg.faults.on_nonfinite == "stop"
        self.task_set = make_task_set(cfg.tasks)
        self.algo = make_algorithm(cfg.algorithm, self.task_set)
        self.envs: dict = {}

    def _episodes(self, env, task: int, rng) -> list:
        """`eval_episodes` episodes, or (with `eval_steps`) whole episodes until that many steps."""
        episodes, steps = [], 0
        while (len(episodes) < self.episodes) if self.step_budget is None else (steps < self.step_budget):
            e = run_episode(self.algo, env, task, rng, explore=False, reseed=not episodes,
                            stop_on_nonfinite=self.stop_on_nonfinite)
            episodes.append(e)
            steps += e.steps + (e.nonfinite is not None)
        return episodes

    def evaluate(self, iteration: int, policy: int, state: PolicyState, tasks: list[int]) -> list[EvalResult]:
        """Mean greedy return of `state` on each of `tasks`, over `eval_episodes` episodes each (or `eval_steps`)."""
        self.algo.set_state(state)
        results = []
        for task in tasks:
            env = self.envs.get(task)
            if env is None:
                env = self.envs[task] = self.task_set.make_env(task, "eval")
            rng = seeding.rng(self.seed, "eval", iteration, policy, task)
            try:
                episodes = self._episodes(env, task, rng)
            except NonFinite as e:
                raise NonFinite(f"E-step of iteration {iteration}, policy {policy}, {e}") from None
            # Skip mode: a cut episode does not count; a pair with none left scores -inf (never assigned
            # unless every policy is as bad).
            kept = [e.ret for e in episodes if e.nonfinite is None]
            mean = sum(kept) / len(kept) if kept else -math.inf
            results.append(EvalResult(policy, task, mean, len(episodes), sum(e.steps for e in episodes),
                                      len(episodes) - len(kept)))
        return results
