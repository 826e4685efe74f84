"""Collector actors (runtime.collectors): they play a policy's M-step episodes and feed its replay actor
while the learner only trains.

A plain class: the runtime wraps it in a Ray actor, several per policy, each
with its own replay client (a stream of its own for a frame replay, see
FrameReplayServer). The learner drives them in rounds: each `collect` call
carries the learner's newest acting weights (`acting_state`, a ref in the
object store) and plays `steps` env steps (rollout.TrainPlay, on
runtime.train_envs_per_actor environments), so the weights a collector acts
with are at most one round old. Episodes in progress carry over to the next
round; the M-step's last round (`finish`) plays them to their end, so every
stored episode is whole, as when the learner plays them itself.

Each collector draws its episodes from its own stream, derived from (seed,
policy, iteration, collector index). Under runtime.collector_order arrival
(the default) the order in which the learner interleaves their data with its
updates depends on timing, so a run with collectors is not bit-reproducible;
under fixed its replay client records its writes (replay_client.Tape) and the
learner makes them, round by round in a fixed order (docs/fault-tolerance.md).
"""
from __future__ import annotations

import time

from emcluster_dist import precision, seeding
from emcluster_dist.algorithms import make_algorithm
from emcluster_dist.config import Config
from emcluster_dist.em import policy_sampler
from emcluster_dist.rollout import TrainPlay
from emcluster_dist.tasks import make_task_set
from emcluster_dist.tasks.batch import make_batch_env
from emcluster_dist.types import Collected, NonFinite, PolicyState, Transition


class Collector:
    """Collector `index` of `policy`: its environments (runtime.train_envs_per_actor), a policy shell
    for acting, its replay client."""

    def __init__(self, cfg: Config, policy: int, index: int, replay):
        self.cfg, self.policy, self.index, self.replay = cfg, policy, index, replay
        self.task_set = make_task_set(cfg.tasks)
        device = "cuda" if cfg.runtime.collector_gpus > 0 else "cpu"
        # the acting precision: runtime.inference_dtype, `auto` resolved for this actor's hardware
        self.acting = precision.choose(cfg.runtime.inference_dtype, device)
        self.algo = make_algorithm(cfg.algorithm, self.task_set, 0, device, self.acting.dtype)
        self.player = TrainPlay(self.algo, make_batch_env(self.task_set, "train", cfg.runtime.train_envs_per_actor),
                                cfg.faults.on_nonfinite == "stop")
        self._iteration: int | None = None

    def _begin(self, iteration: int, plan) -> None:
        self._iteration = iteration
        rng = seeding.rng(self.cfg.seed, "collect", self.policy, iteration, self.index)
        self.player.begin(policy_sampler(self.cfg.em.task_sampling, plan, self.policy, rng), rng)

    def _store(self, t: Transition) -> list:
        self.replay.add(t)
        return []

    def collect(self, iteration: int, plan, state: PolicyState, steps: int,
                finish: bool = False) -> Collected:
        """Play `steps` env steps on tasks drawn from the policy's assigned set with `state`'s weights,
        or, with `finish`, only the episodes in progress to their end."""
        start = time.perf_counter()
        if iteration != self._iteration:
            self._begin(iteration, plan)
        self.algo.load_acting_state(state)
        try:
            got = (self.player.play(0, None, self._store, self.replay.abandon_episode) if finish
                   else self.player.play(steps, steps, self._store, self.replay.abandon_episode))
        except NonFinite as e:
            raise NonFinite(f"policy {self.policy}, M-step of iteration {iteration}, collector {self.index}, {e}") from None
        self.replay.flush()
        return Collected(got.steps, got.task_steps, got.returns, got.skipped, time.perf_counter() - start,
                         not self.player.in_progress, self.replay.recorded())
