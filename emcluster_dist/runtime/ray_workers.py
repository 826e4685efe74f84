"""The workers as Ray actors: one learner per policy, a pool of evaluators."""
from __future__ import annotations

import math
import re
from itertools import groupby

import numpy as np
import ray
from ray.exceptions import RayError, RayTaskError

from emcluster_dist.algorithms import algorithm_class
from emcluster_dist.config import Config
from emcluster_dist.evaluator import Evaluator
from emcluster_dist.learner import Learner, replay_args
from emcluster_dist.replay import ReplayServer
from emcluster_dist.runtime.pool import ActorPool
from emcluster_dist.runtime.replay_client import RemoteReplay
from emcluster_dist.tasks import make_task_set
from emcluster_dist.types import EvalResult, PolicyState, RunError, TrainResult


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def _failure(e: RayError) -> tuple[str, str]:
    """('died', cause) for a dead actor, ('failed', cause) for an exception raised inside it (a
    dead replay actor among them); the cause is the last line of Ray's report."""
    lines = [l.strip() for l in _ANSI.sub("", str(e)).splitlines() if l.strip()]
    return ("failed" if isinstance(e, RayTaskError) else "died"), (lines[-1] if lines else type(e).__name__)


class LearnerDied(RunError):
    """A learner actor died or failed (its replay actor included); the run stops with the last checkpoint intact."""


class WorkerStartFailed(RunError):
    """An actor raised while starting (for example a GPU learner whose torch sees no CUDA device)."""


LearnerActor = ray.remote(Learner)
EvaluatorActor = ray.remote(Evaluator)
ReplayActor = ray.remote(ReplayServer)


def n_replay_actors(cfg: Config, n_policies: int) -> int:
    """One replay actor per policy for replay-based algorithms with `replay.actor`, else none."""
    return n_policies if algorithm_class(cfg.algorithm.kind).uses_replay and cfg.replay.actor else 0


class RayWorkers:
    """Implements the driver's `Workers` interface on Ray actors.

    A replay-based algorithm gets a replay-buffer actor per policy (unless
    `replay.actor` is false); the learner reaches it through a RemoteReplay
    client.

    Each policy's state goes into the object store once per E-step (the
    learner's `get_state` result) and every evaluator call takes it by
    reference. The assignment is put once per M-step and every learner gets
    the same ref.
    """

    def __init__(self, cfg: Config, n_policies: int, learner_cpus: float, evaluator_cpus: float):
        self.replays = []
        clients = [None] * n_policies
        if n_replay_actors(cfg, n_policies):
            args = replay_args(cfg, make_task_set(cfg.tasks))
            self.replays = [ReplayActor.options(num_cpus=learner_cpus).remote(*args) for _ in range(n_policies)]
            clients = [RemoteReplay(r, cfg.replay.chunk, cfg.replay.prefetch) for r in self.replays]
        self.learners = [LearnerActor.options(num_cpus=learner_cpus, num_gpus=cfg.runtime.learner_gpus).remote(
            cfg, i, clients[i]) for i in range(n_policies)]
        self.evaluators = [EvaluatorActor.options(num_cpus=evaluator_cpus).remote(cfg)
                           for _ in range(cfg.runtime.evaluators)]
        try:
            ray.get([a.__ray_ready__.remote() for a in self.learners + self.evaluators + self.replays])
        except RayError as e:
            self.close()
            raise WorkerStartFailed(f"an actor failed to start: {_failure(e)[1]}") from None
        self.pool = ActorPool(self.evaluators)
        self._state_refs: list[ray.ObjectRef] | None = None

    @classmethod
    def start(cls, cfg: Config, n_policies: int) -> "RayWorkers":
        """Size the actors to the connected cluster (refusing what does not fit) and start them."""
        from emcluster_dist.runtime.cluster import check_gpus, plan_cpus

        check_gpus(cfg.runtime, n_policies)
        return cls(cfg, n_policies, *plan_cpus(cfg.runtime, n_policies, n_replay_actors(cfg, n_policies)))

    def _states(self) -> list[ray.ObjectRef]:
        if self._state_refs is None:
            self._state_refs = [learner.get_state.remote() for learner in self.learners]
        return self._state_refs

    def work_items(self, pairs: list[tuple[int, int]]) -> list[tuple[int, list[int]]]:
        """(policy, tasks) chunks: about two per evaluator, never mixing policies."""
        by_policy = [(p, [t for _, t in g]) for p, g in groupby(pairs, key=lambda pair: pair[0])]
        per_policy = max(1, math.ceil(2 * len(self.pool.actors) / max(1, len(by_policy))))
        items = []
        for policy, tasks in by_policy:
            for chunk in np.array_split(np.asarray(tasks), min(per_policy, len(tasks))):
                items.append((policy, [int(t) for t in chunk]))
        return items

    def evaluate(self, iteration: int, pairs: list[tuple[int, int]]) -> list[EvalResult]:
        states = self._states()
        chunks = self.pool.map(
            lambda actor, item: actor.evaluate.remote(iteration, item[0], states[item[0]], item[1]),
            self.work_items(pairs))
        return [r for chunk in chunks for r in chunk]

    def _get_from_learners(self, refs: list[ray.ObjectRef], what: str) -> list:
        try:
            return ray.get(refs)
        except RayError:
            for policy, ref in enumerate(refs):
                try:
                    ray.get(ref)
                except RayError as e:
                    verb, cause = _failure(e)
                    raise LearnerDied(f"the learner of policy {policy} {verb} during {what} ({cause}); "
                                      "the last checkpoint is intact, continue with --resume") from None
            raise

    def train(self, iteration: int, assignment: np.ndarray) -> list[TrainResult]:
        assignment_ref = ray.put(np.asarray(assignment))
        self._state_refs = None
        return self._get_from_learners(
            [learner.train.remote(iteration, assignment_ref) for learner in self.learners],
            f"the M-step of iteration {iteration}")

    def get_states(self) -> list[PolicyState]:
        return self._get_from_learners(self._states(), "a state fetch")

    def set_states(self, states: list[PolicyState]) -> None:
        ray.get([learner.set_state.remote(s) for learner, s in zip(self.learners, states, strict=True)])
        self._state_refs = None

    def close(self) -> None:
        for actor in self.learners + self.evaluators + self.replays:
            ray.kill(actor)
