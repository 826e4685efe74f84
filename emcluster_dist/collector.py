"""Collector actors (runtime.collectors): they play a policy's M-step episodes and feed its replay actor
while the learner only trains.

A plain class: the runtime wraps it in a Ray actor, several per policy, each
with its own replay client (a stream of its own for a frame replay, see
FrameReplayServer). The learner drives them in rounds: each `collect` call
carries the learner's newest acting weights (`acting_state`, a ref in the
object store) and plays `steps` env steps, so the weights a collector acts
with are at most one round old. An episode in progress carries over to the
next round; the M-step's last round (`finish`) plays it to its end, so every
stored episode is whole, as when the learner plays them itself.

Each collector draws its episodes from its own stream, derived from (seed,
policy, iteration, collector index). The order in which the learner
interleaves their data with its updates depends on timing, so a run with
collectors is not bit-reproducible (docs/fault-tolerance.md).
"""
from __future__ import annotations

import time

from emcluster_dist import seeding
from emcluster_dist.algorithms import make_algorithm
from emcluster_dist.config import Config
from emcluster_dist.em import make_sampler, tasks_of
from emcluster_dist.rollout import nonfinite
from emcluster_dist.tasks import make_task_set
from emcluster_dist.types import Collected, NonFinite, PolicyState, Transition


def add_transition(replay, t: Transition, frames: bool) -> None:
    """Store one transition: a frame replay takes the step's fields, a transition replay one row."""
    if frames:
        replay.add(t.obs, t.action, t.reward, t.next_obs, t.terminated, t.truncated, t.task)
    else:
        replay.add(t.as_batch())


class Collector:
    """Collector `index` of `policy`: its environments, a policy shell for acting, its replay client."""

    def __init__(self, cfg: Config, policy: int, index: int, replay):
        self.cfg, self.policy, self.index, self.replay = cfg, policy, index, replay
        self.task_set = make_task_set(cfg.tasks)
        device = "cuda" if cfg.runtime.collector_gpus > 0 else "cpu"
        self.algo = make_algorithm(cfg.algorithm, self.task_set, 0, device)
        self.frames = getattr(self.algo, "frame_replay", False)
        self.stop_on_nonfinite = cfg.faults.on_nonfinite == "stop"
        self.envs: dict = {}
        self._iteration: int | None = None
        self._episode: list | None = None          # [task, env, obs, return, steps] of the episode in progress

    def _begin(self, iteration: int, assignment) -> None:
        self._iteration = iteration
        self.rng = seeding.rng(self.cfg.seed, "collect", self.policy, iteration, self.index)
        self.sampler = make_sampler(self.cfg.em.task_sampling, tasks_of(assignment, self.policy), self.rng)
        self.seeded: set[int] = set()
        self._episode = None

    def _new_episode(self) -> list:
        task = self.sampler.next_task()
        env = self.envs.get(task)
        if env is None:
            env = self.envs[task] = self.task_set.make_env(task, "train")
        obs, _ = env.reset(seed=int(self.rng.integers(2**31)) if task not in self.seeded else None)
        self.seeded.add(task)
        return [task, env, obs, 0.0, 0]

    def collect(self, iteration: int, assignment, state: PolicyState, steps: int,
                finish: bool = False) -> Collected:
        """Play `steps` env steps on tasks drawn from the policy's assigned set with `state`'s weights,
        or, with `finish`, only the episode in progress to its end."""
        start = time.perf_counter()
        if iteration != self._iteration:
            self._begin(iteration, assignment)
        self.algo.load_acting_state(state)
        played, runs, returns, skipped = 0, [], [], 0
        while (self._episode is not None) if finish else (played < steps):
            if self._episode is None:
                self._episode = self._new_episode()
            ep = self._episode
            task, env, obs = ep[0], ep[1], ep[2]
            action = self.algo.act(obs, task, True, self.rng)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            played += 1
            if runs and runs[-1][0] == task:
                runs[-1][1] += 1
            else:
                runs.append([task, 1])
            bad = nonfinite(reward, next_obs)
            if bad:
                if self.stop_on_nonfinite:
                    raise NonFinite(f"policy {self.policy}, M-step of iteration {iteration}, collector "
                                    f"{self.index}, task {task}, step {ep[4] + 1} of the episode: non-finite "
                                    f"{bad} (faults.on_nonfinite=stop)")
                self.replay.abandon_episode(task)       # the bad step is counted, not stored
                self._episode, skipped = None, skipped + 1
                continue
            add_transition(self.replay, Transition(obs, action, reward, next_obs, terminated, truncated, task),
                           self.frames)
            ep[2], ep[3], ep[4] = next_obs, ep[3] + reward, ep[4] + 1
            if terminated or truncated:
                self.sampler.record(task, ep[4])
                returns.append(ep[3])
                self._episode = None
        self.replay.flush()
        return Collected(played, [(t, n) for t, n in runs], returns, skipped, time.perf_counter() - start,
                         self._episode is None)
