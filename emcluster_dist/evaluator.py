"""The E-step worker: scores one policy on a list of tasks (greedy, mean return over k episodes).

A plain class: the runtime wraps it in a Ray actor; tests and `emcluster eval`
use it in-process.
"""
from __future__ import annotations

import math
from itertools import groupby

from emcluster_dist import precision, seeding
from emcluster_dist.algorithms import make_algorithm
from emcluster_dist.config import Config
from emcluster_dist.em.rules import full_request, policies_of
from emcluster_dist.rollout import batch_groups, pairs_per_batch, play_greedy
from emcluster_dist.tasks import envs_per_actor, make_task_set
from emcluster_dist.tasks.batch import make_batch_env
from emcluster_dist.types import EvalRequest, EvalResult, NonFinite, PolicyState


def start_seed(root: int, iteration: int, task: int, episode: int, stream: str = "eval_start") -> int:
    """The seed of episode `episode` of `task` in the E-step of `iteration` (from start-state stream
    `stream`): the same for every policy, so the E-step's argmax compares policies on the same start
    states (common random numbers)."""
    return int(seeding.rng(root, stream, iteration, task, episode).integers(2**31))


def eval_envs(cfg: Config, n_tasks: int) -> int:
    """Environments an evaluator steps at once: envs_per_actor, or with runtime.eval_batch pool (a
    step-budget E-step: a batch is that many tasks) at most the full E-step's pairs over
    runtime.evaluators, so that no work item is longer than the mean load where the pairs allow it.
    From the config only (not the live pool), so the same config always batches the same way."""
    n = envs_per_actor(cfg)
    if cfg.runtime.eval_batch != "pool":
        return n
    pairs = policies_of(cfg.em, n_tasks) * n_tasks
    return min(n, max(1, pairs // cfg.runtime.evaluators))


def eval_batch_size(cfg: Config, request: EvalRequest | None = None, n_tasks: int | None = None) -> int:
    """How many tasks of a policy one batch of `request` (default the full E-step) plays together
    (`rollout.pairs_per_batch`)."""
    request = request or full_request(cfg.em)
    n_tasks = len(make_task_set(cfg.tasks).names) if n_tasks is None else n_tasks
    if cfg.runtime.eval_batch == "queue" and request.steps is not None:
        # every task of the policy in one batch: a slot whose task has played its budget takes the
        # next task, so slots idle only at the end of a policy's E-step, not at each batch's end
        return n_tasks
    return pairs_per_batch(eval_envs(cfg, n_tasks), None if request.steps is not None else request.episodes)


def work_items(pairs: list[tuple[int, int]], per_batch: int, evaluators: int) -> list[tuple[int, list[int]]]:
    """The E-step's (policy, tasks) work items for `evaluators` actors: each policy's tasks in its fixed
    batches (`rollout.batch_groups`), consecutive whole batches bundled so that there are about two
    items per evaluator (fewer Ray calls; a lost evaluator's item is rerun elsewhere), never mixing
    policies. An item's batches are the ones `Evaluator.evaluate` cuts its tasks into, so how the
    batches are bundled changes no score."""
    by_policy = [(policy, batch_groups([t for _, t in g], per_batch))
                 for policy, g in groupby(pairs, key=lambda pair: pair[0])]
    per_policy = max(1, math.ceil(2 * evaluators / max(1, len(by_policy))))
    items = []
    for policy, groups in by_policy:
        bundles = min(per_policy, len(groups))
        for b in range(bundles):            # contiguous runs of whole groups, as even as they go
            chunk = groups[b * len(groups) // bundles:(b + 1) * len(groups) // bundles]
            items.append((policy, [t for group in chunk for t in group]))
    return items


class Evaluator:
    """Holds `runtime.envs_per_actor` environment slots and one policy shell that each call loads a state into.

    A call's tasks are played in fixed groups (`rollout.batch_groups`), each group's episodes on the
    slots at once with one forward pass per step; a group's action draws come from a stream derived
    from (iteration, policy, the group's first task), so a score does not depend on which evaluator
    computes it, how many share the work, or how often it is retried.
    """

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.seed = cfg.seed
        self.full = full_request(cfg.em)
        self.stop_on_nonfinite = cfg.faults.on_nonfinite == "stop"
        self.task_set = make_task_set(cfg.tasks)
        # An evaluator given GPUs by Ray (runtime.evaluator_gpus) acts on CUDA.
        device = "cuda" if cfg.runtime.evaluator_gpus > 0 else "cpu"
        # the acting precision: runtime.inference_dtype, `auto` resolved for this actor's hardware
        self.acting = precision.choose(cfg.runtime.inference_dtype, device)
        self.algo = make_algorithm(cfg.algorithm, self.task_set, 0, device, self.acting.dtype)
        self.n_envs = eval_envs(cfg, len(self.task_set.names))
        self.env = make_batch_env(self.task_set, "eval", self.n_envs)

    def evaluate(self, iteration: int, policy: int, state: PolicyState, tasks: list[int],
                 request: EvalRequest | None = None) -> list[EvalResult]:
        """Mean greedy return of `state` on each of `tasks`, over what `request` asks (default the full
        E-step: em.eval_episodes episodes each, or em.eval_steps), episodes numbered on from the
        request's first, each group's action draws from the request's stream."""
        request = request or self.full
        # acting needs the acting part only (a replay algorithm's actor or online network and its
        # counters): loading the whole state would also make and fill the optimizers
        load = getattr(self.algo, "load_acting_state", self.algo.set_state)
        load(state)
        results = []
        for group in batch_groups(tasks, eval_batch_size(self.cfg, request, len(self.task_set.names))):
            rng = seeding.rng(self.seed, request.stream, iteration, policy, group[0], *request.stream_index)
            try:
                plays = play_greedy(self.algo, self.env, group,
                                    lambda task, j: start_seed(self.seed, iteration, task,
                                                               request.first_episode((policy, task)) + j,
                                                               request.start_stream), rng,
                                    episodes=request.episodes, step_budget=request.budget(policy, group),
                                    min_episodes=request.min_episodes,
                                    stop_on_nonfinite=self.stop_on_nonfinite,
                                    ahead=self.cfg.runtime.eval_batch == "queue")
            except NonFinite as e:
                raise NonFinite(f"E-step of iteration {iteration}, policy {policy}, {e}") from None
            results += [EvalResult(policy, task, play.mean, play.episodes, play.steps, play.skipped,
                                   tuple(play.by_episode))
                        for task, play in zip(group, plays)]
        return results
