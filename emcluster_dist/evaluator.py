"""The E-step worker: scores one policy on a list of tasks (greedy, mean return over k episodes).

A plain class: the runtime wraps it in a Ray actor; tests and `emcluster eval`
use it in-process.
"""
from __future__ import annotations

from emcluster_dist import seeding
from emcluster_dist.algorithms import make_algorithm
from emcluster_dist.config import Config
from emcluster_dist.rollout import batch_groups, pairs_per_batch, play_greedy
from emcluster_dist.tasks import envs_per_actor, make_task_set
from emcluster_dist.tasks.batch import make_batch_env
from emcluster_dist.types import EvalResult, NonFinite, PolicyState


def start_seed(root: int, iteration: int, task: int, episode: int) -> int:
    """The seed of episode `episode` of `task` in the E-step of `iteration`: the same for every policy,
    so the E-step's argmax compares policies on the same start states (common random numbers)."""
    return int(seeding.rng(root, "eval_start", iteration, task, episode).integers(2**31))


class Evaluator:
    """Holds `runtime.envs_per_actor` environment slots and one policy shell that each call loads a state into.

    A call's tasks are played in fixed groups (`rollout.batch_groups`), each group's episodes on the
    slots at once with one forward pass per step; a group's action draws come from a stream derived
    from (iteration, policy, the group's first task), so a score does not depend on which evaluator
    computes it, how many share the work, or how often it is retried.
    """

    def __init__(self, cfg: Config):
        self.seed = cfg.seed
        self.episodes = cfg.em.eval_episodes
        self.step_budget = cfg.em.eval_steps
        self.stop_on_nonfinite = cfg.faults.on_nonfinite == "stop"
        self.task_set = make_task_set(cfg.tasks)
        # An evaluator given GPUs by Ray (runtime.evaluator_gpus) acts on CUDA.
        device = "cuda" if cfg.runtime.evaluator_gpus > 0 else "cpu"
        self.algo = make_algorithm(cfg.algorithm, self.task_set, 0, device, cfg.runtime.inference_dtype)
        self.n_envs = envs_per_actor(cfg)
        self.per_batch = pairs_per_batch(self.n_envs, None if self.step_budget is not None else self.episodes)
        self.env = make_batch_env(self.task_set, "eval", self.n_envs)

    def evaluate(self, iteration: int, policy: int, state: PolicyState, tasks: list[int]) -> list[EvalResult]:
        """Mean greedy return of `state` on each of `tasks`, over `eval_episodes` episodes each (or `eval_steps`)."""
        self.algo.set_state(state)
        results = []
        for group in batch_groups(tasks, self.per_batch):
            rng = seeding.rng(self.seed, "eval", iteration, policy, group[0])
            try:
                plays = play_greedy(self.algo, self.env, group,
                                    lambda task, episode: start_seed(self.seed, iteration, task, episode), rng,
                                    episodes=self.episodes, step_budget=self.step_budget,
                                    stop_on_nonfinite=self.stop_on_nonfinite)
            except NonFinite as e:
                raise NonFinite(f"E-step of iteration {iteration}, policy {policy}, {e}") from None
            results += [EvalResult(policy, task, play.mean, play.episodes, play.steps, play.skipped)
                        for task, play in zip(group, plays)]
        return results
