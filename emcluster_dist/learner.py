"""The M-step worker: trains one policy for T_M environment steps on its assigned tasks.

A plain class: the runtime wraps it in a Ray actor (one per policy); tests
use it in-process. A replay-based algorithm gets one replay per policy for the
life of the run, shared by all of its tasks (one ring per task for the
multi-task algorithms), each transition stored with its task id: in this
process (`LocalReplay`), or a replay actor behind a client
the runtime hands in (`runtime.replay_client.RemoteReplay`), which adds in
chunks and prefetches batches. With collector actors (runtime.collectors,
handed in as `runtime.collector_rounds.CollectorRounds`) the learner plays no
episodes: the collectors fill its replay actor and it only trains.
"""
from __future__ import annotations

import dataclasses
import time
from collections import deque

import numpy as np

from emcluster_dist import precision, seeding
from emcluster_dist.algorithms import algorithm_class, make_algorithm
from emcluster_dist.config import Config
from emcluster_dist.em import policy_sampler
from emcluster_dist.em import rules as em_rules
from emcluster_dist.frame_replay import FrameReplayServer, frame_ring_bytes
from emcluster_dist.replay import LocalReplay, ReplayServer, ReplaySpec, bytes_per_transition
from emcluster_dist.rollout import MetricMeans, TrainPlay
from emcluster_dist.tasks import make_task_set
from emcluster_dist.tasks.batch import make_batch_env
from emcluster_dist.types import NonFinite, Plan, PolicyState, TrainResult, Transition


def replay_spec(cfg: Config, task_set) -> ReplaySpec | None:
    """One policy's replay as the algorithm's `replay_kind` and the config imply it (None: no replay):
    a ring shared by its tasks, a ring per task (algorithms that learn from every task in each update),
    or stacked frames with a ring per game (IQN)."""
    kind = algorithm_class(cfg.algorithm.kind).replay_kind
    if kind is None:
        return None
    a, space = cfg.algorithm, task_set.observation_space
    n_tasks = len(task_set.names)
    if kind == "frames":
        # a ring per game, allocated when the game is first played: a per-task policy fills one
        filled = len(em_rules.trainable_tasks(cfg.em, n_tasks, 0))
        # with replay.persist, the log rows not yet on disk (up to replay.segment_rows of them, a frame and a
        # next frame each) and their copy on the way there
        pending = 4 * cfg.replay.segment_rows * int(np.prod(space.shape[1:])) if cfg.replay.persist else 0
        return ReplaySpec(FrameReplayServer, (a.buffer_capacity, space.shape[1:], space.shape[0], n_tasks, a.n_step,
                                              a.gamma, a.reward_clip),
                          filled * frame_ring_bytes(a.buffer_capacity, space.shape[1:]) + pending)
    per_task = n_tasks if kind == "ring_per_task" else None
    return ReplaySpec(ReplayServer, (a.buffer_capacity, space.shape, task_set.action_space.shape, per_task),
                      a.buffer_capacity * (per_task or 1) * bytes_per_transition(space.shape, task_set.action_space.shape))


class Learner:
    """One policy, its training environments, its replay (if any) and its M-step loop."""

    def __init__(self, cfg: Config, policy: int, replay=None, collectors=None):
        self.cfg, self.policy = cfg, policy
        # runtime.collector_rounds.CollectorRounds: the collector actors playing this policy's episodes
        self.collectors = collectors
        self.task_set = make_task_set(cfg.tasks)
        # A learner given GPUs by Ray (runtime.learner_gpus) trains on CUDA; Ray sets CUDA_VISIBLE_DEVICES.
        device = "cuda" if cfg.runtime.learner_gpus > 0 else "cpu"
        # the acting precision of the episodes it plays (runtime.inference_dtype; auto: for its hardware)
        self.acting = precision.choose(cfg.runtime.inference_dtype, device)
        self.algo = make_algorithm(cfg.algorithm, self.task_set,
                                   seeding.rng(cfg.seed, "init", policy).integers(2**31), device,
                                   self.acting.dtype)
        if self.algo.uses_replay:
            self.algo.make_optimizers()
        # replay.Replay: a replay actor's client the runtime hands in, or the policy's replay in this process
        self.replay = replay
        if self.algo.uses_replay and replay is None:
            self.replay = LocalReplay(replay_spec(cfg, self.task_set).make())
        # env steps played (or received from collectors) and updates made, in this process's life: what
        # the runtime watches for a stalled M-step (faults.m_step_stall_s); read from another thread
        self.steps_done = 0
        self.updates_done = 0
        self.player = None if collectors else TrainPlay(
            self.algo, make_batch_env(self.task_set, "train", cfg.runtime.train_envs_per_actor),
            cfg.faults.on_nonfinite == "stop")

    def _online_step(self, t: Transition) -> list[dict[str, float]]:
        self.steps_done += 1
        return [self.algo.update(t)]

    def _update(self, task: int, rng: np.random.Generator) -> dict[str, float] | None:
        """One update on a replay batch (for `task`'s head with a frame replay); None while no ring has a
        usable transition yet."""
        batch = self.replay.sample(self.algo.batch_size, rng, task)
        if batch is None:
            return None
        metrics = self.algo.learn(batch, rng)
        self.updates_done += 1
        if metrics.get("nonfinite_loss") and self.cfg.faults.on_nonfinite == "stop":
            raise NonFinite(f"task {task}: non-finite loss in update {self.algo.updates + 1} "
                            "(faults.on_nonfinite=stop)")
        return metrics

    def _replay_step(self, t: Transition, rng: np.random.Generator) -> list[dict[str, float]]:
        self.replay.add(t)
        self.steps_done += 1
        out = []
        for _ in range(self.algo.on_env_step()):
            metrics = self._update(t.task, rng)
            if metrics is not None:
                out.append(metrics)
        return out

    def train(self, iteration: int, plan: Plan | np.ndarray, budget: int | None = None) -> TrainResult:
        """Whole episodes on tasks drawn from this policy's share of `plan` (types.Plan) until T_M steps are reached
        (runtime.train_envs_per_actor environments at once; episodes start while fewer are played).

        `budget` replaces T_M (em.steps_per_m_step) for this call (benchmarks), as the plan's budget for
        this policy does where it has one (em.n_policies grow).
        The stream is derived from (seed, policy, iteration), so an M-step redone
        after a restart or a resume takes the same episodes.
        """
        start = time.perf_counter()
        rng = seeding.rng(self.cfg.seed, "mstep", self.policy, iteration)
        budget = Plan.of(plan).budget(self.policy, self.cfg.em.steps_per_m_step) if budget is None else budget
        warmed_again = self._warm_again_if_empty()
        result = (self._train_from_collectors(iteration, plan, budget, rng, start) if self.collectors
                  else self._train_playing(iteration, plan, budget, rng, start))
        return dataclasses.replace(result, warmed_again=warmed_again) if warmed_again else result

    def _warm_again_if_empty(self) -> int:
        """A replay algorithm whose replay is empty though it has trained (replay.persist off: a resume,
        or a replay actor replaced) warms up again, as a fresh policy does: no updates on a replay of a
        few rows. Returns the warm-up's steps (0: none begun). With the replay on disk it comes back
        with its rows, so it is not asked."""
        if (self.replay is None or self.cfg.replay.persist or self.algo.env_steps == 0
                or self.replay.size() > 0):
            return 0
        return self.algo.warm_again()

    def _train_playing(self, iteration: int, plan: Plan | np.ndarray, budget: int, rng: np.random.Generator,
                       start: float) -> TrainResult:
        self.player.begin(policy_sampler(self.cfg.em.task_sampling, plan, self.policy, rng), rng)
        on_step = (lambda t: self._replay_step(t, rng)) if self.replay is not None else self._online_step
        on_cut = self.replay.abandon_episode if self.replay is not None else None
        try:
            got = self.player.play(budget, None, on_step, on_cut)
        except NonFinite as e:
            raise NonFinite(f"policy {self.policy}, M-step of iteration {iteration}, {e}") from None
        if self.replay is not None:
            self.replay.drain()
        return self._result(got.steps, got.returns, got.metrics, got.skipped, start)

    def _result(self, steps: int, returns: list[float], metrics: MetricMeans, skipped: int, start: float,
                **extra: float) -> TrainResult:
        extra["updates"] = float(metrics.updates)
        if isinstance(self.replay, LocalReplay):     # a replay actor's size: the runtime adds it
            extra["replay_size"] = float(len(self.replay))
        if skipped or "nonfinite_loss" in metrics.sums:
            extra["nonfinite_skipped"] = float(skipped + metrics.sums.get("nonfinite_loss", 0.0))
        mean_return = float(np.mean(returns)) if returns else float("nan")
        return TrainResult(self.policy, steps, len(returns), mean_return, time.perf_counter() - start,
                           {**metrics.means(), **extra})

    def _train_from_collectors(self, iteration: int, plan: Plan | np.ndarray, budget: int,
                               rng: np.random.Generator, start: float) -> TrainResult:
        """The M-step with collector actors (runtime.collectors): they play, this process only trains.

        Rounds of at most `collector_sync_steps` steps are handed out until T_M
        steps are promised, each with the newest weights (runtime.collector_rounds);
        then each collector's last round finishes its episode in progress. The
        updates due for every step played (the algorithm's own schedule:
        warm-up, update period, target copies) are queued with the step's task
        and run while the collectors play.
        """
        rounds = self.collectors
        rounds.start(iteration, plan, budget, self.algo.updates, self.algo.acting_state)
        played, returns, metrics, skipped, busy_s = 0, [], MetricMeans(), 0, 0.0
        due: deque[int] = deque()
        while rounds.running or due:
            # the weights' version is the update count: a new ray.put only when a round starts after updates
            for got in rounds.poll(not due, self.algo.updates, self.algo.acting_state):
                if got.calls:                   # runtime.collector_order fixed: the round's replay writes
                    self.replay.forward(got.calls)
                self.steps_done += got.steps
                played += got.steps
                returns += got.returns
                skipped += got.skipped
                busy_s += got.wall_s
                for task, n in got.task_steps:
                    for _ in range(n):
                        due.extend([task] * self.algo.on_env_step())
            if due:
                task = due.popleft()
                try:
                    m = self._update(task, rng)
                except NonFinite as e:
                    raise NonFinite(f"policy {self.policy}, M-step of iteration {iteration}, {e}") from None
                if m is not None:
                    metrics.add(m)
        self.replay.drain()
        return self._result(played, returns, metrics, skipped, start,
                            collector_steps_per_s=played / busy_s if busy_s > 0 else 0.0)

    def progress(self) -> int:
        """Env steps and updates done so far in this process: it grows while an M-step makes progress."""
        return self.steps_done + self.updates_done

    def get_state(self) -> PolicyState:
        return self.algo.get_state()

    def set_state(self, state: PolicyState) -> None:
        self.algo.set_state(state)

    def dump_replay(self):
        """The buffer of the replay in this process (replay.actor false), for a child's copy (em.n_policies
        grow; replay.CopyableService)."""
        return self.replay.service.dump()

    def load_replay(self, buffer) -> int:
        """The replay in this process becomes `buffer` (a parent's, copied); returns its rows."""
        return self.replay.service.load(buffer)
