"""Run episodes: one policy on one task (`run_episode`), or greedily on many environments at once
(`play_greedy`, the E-step's batched play)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import gymnasium as gym
import numpy as np

from emcluster_dist.algorithms import Algorithm
from emcluster_dist.tasks.batch import BatchEnv
from emcluster_dist.types import NonFinite, Transition

# Called with every transition of a training episode; returns the metrics of each update it made.
StepHook = Callable[[Transition], list[dict[str, float]]]


class MetricMeans:
    """Running means of update metrics, each over the updates that reported it."""

    def __init__(self):
        self.sums: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self.updates = 0

    def add(self, metrics: dict[str, float]) -> None:
        self.updates += 1
        for key, value in metrics.items():
            self.sums[key] = self.sums.get(key, 0.0) + value
            self.counts[key] = self.counts.get(key, 0) + 1

    def merge(self, other: "MetricMeans") -> None:
        self.updates += other.updates
        for key, value in other.sums.items():
            self.sums[key] = self.sums.get(key, 0.0) + value
            self.counts[key] = self.counts.get(key, 0) + other.counts[key]

    def means(self) -> dict[str, float]:
        return {key: self.sums[key] / self.counts[key] for key in self.sums}


@dataclass
class Episode:
    """The outcome of one episode: undiscounted return, length, and the learning done in it.

    `nonfinite` names what was not finite if the episode was cut there (skip mode)."""

    ret: float
    steps: int
    terminated: bool
    metrics: MetricMeans
    nonfinite: str | None = None


def nonfinite(reward: float, obs) -> str | None:
    """What is NaN or inf in a step's reward or (float) observation, or None."""
    if not math.isfinite(reward):
        return f"reward {reward}"
    if isinstance(obs, np.ndarray) and obs.dtype.kind == "f" and not np.isfinite(obs).all():
        return "observation " + np.array2string(obs, threshold=8)
    return None


def run_episode(algo: Algorithm, env: gym.Env, task: int, rng: np.random.Generator,
                *, explore: bool, reseed: bool, on_step: StepHook | None = None,
                stop_on_nonfinite: bool = True) -> Episode:
    """One episode from reset to termination or truncation.

    With `reseed`, the environment's own generator is reseeded from `rng`
    (callers do this on an environment's first episode in a unit of work, so
    that the unit is fixed by the caller's stream; later resets continue the
    environment's generator). `on_step` sees every transition as it happens:
    the learner's hook updates an online algorithm, or fills replay and runs
    the updates that are due.

    A NaN or inf reward or observation raises NonFinite (naming the task and
    step) or, without `stop_on_nonfinite`, ends the episode before that step,
    which is then neither counted nor learned from.
    """
    obs, _ = env.reset(seed=int(rng.integers(2**31)) if reseed else None)
    total, steps = 0.0, 0
    metrics = MetricMeans()
    while True:
        action = algo.act(obs, task, explore, rng)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        bad = nonfinite(reward, next_obs)
        if bad:
            if stop_on_nonfinite:
                raise NonFinite(f"task {task}, step {steps + 1} of the episode: non-finite {bad} "
                                "(faults.on_nonfinite=stop)")
            return Episode(total, steps, False, metrics, bad)
        total += reward
        steps += 1
        if on_step is not None:
            for m in on_step(Transition(obs, action, reward, next_obs, terminated, truncated, task)):
                metrics.add(m)
        if terminated or truncated:
            return Episode(total, steps, bool(terminated), metrics)
        obs = next_obs


# ---------------------------------------------------------------- batched greedy play (the E-step)


@dataclass
class PairPlay:
    """What greedy play gave on one task: complete episodes' returns (in episode order), all episodes
    played, steps (a cut episode's bad step included) and episodes cut by a non-finite value."""

    returns: list[float]
    episodes: int
    steps: int
    skipped: int

    @property
    def mean(self) -> float:
        """Mean return of the complete episodes; -inf if none (never assigned unless every policy is as bad)."""
        return sum(self.returns) / len(self.returns) if self.returns else -math.inf


def pairs_per_batch(n_envs: int, episodes: int | None) -> int:
    """How many tasks one batch of `n_envs` environments plays together (`play_greedy`'s `tasks`).

    With `episodes` per task, a task takes min(episodes, n_envs) environments at once; with a step
    budget (None), one, since a budget's episodes are played one after another, as the
    single-environment protocol counts them (a budget overruns by at most its last episode)."""
    return max(1, n_envs // (1 if episodes is None else min(episodes, n_envs)))


def batch_groups(tasks: Sequence[int], per_batch: int) -> list[list[int]]:
    """`tasks` in consecutive groups of `per_batch`, each played as one batch with its own stream:
    fixed by the config, so scores do not depend on how many evaluators share the work."""
    tasks = [int(t) for t in tasks]
    return [tasks[i:i + per_batch] for i in range(0, len(tasks), per_batch)]


def play_greedy(algo: Algorithm, env: BatchEnv, tasks: Sequence[int], start_seed: Callable[[int, int], int],
                rng: np.random.Generator, *, episodes: int | None, step_budget: int | None = None,
                stop_on_nonfinite: bool = True) -> list[PairPlay]:
    """Greedy episodes of `algo` on each of `tasks`, all on `env`'s slots at once: `episodes` per task,
    or (with `step_budget`) whole episodes, one at a time per task, until that many steps.

    Each step runs one forward pass (`algo.act_batch`) for every live slot. A slot whose episode ends
    starts the next episode of the first task (in `tasks` order) that still needs one; episode j of
    `task` starts from `start_seed(task, j)`, the same for every policy (common random numbers).
    A NaN or inf reward or observation raises NonFinite (naming task and step) or, without
    `stop_on_nonfinite`, cuts that episode: its bad step is counted, its return is not.
    """
    n = len(tasks)
    plays = [PairPlay([], 0, 0, 0) for _ in range(n)]
    started = [0] * n
    running = [0] * n
    steps = np.zeros(n, np.int64)
    done: list[dict[int, float | None]] = [{} for _ in range(n)]     # episode index -> return (None: cut)
    pair = np.full(env.n, -1)              # which of `tasks` each slot plays; -1: idle
    episode = np.zeros(env.n, np.int64)
    ret = np.zeros(env.n)
    length = np.zeros(env.n, np.int64)
    slot_task = np.zeros(env.n, np.int64)
    buf: np.ndarray | None = None

    def needs(p: int) -> bool:
        if step_budget is None:
            return started[p] < episodes
        return running[p] == 0 and steps[p] < step_budget

    changed = True          # a slot ended: refill idle slots and recompute the live ones
    while True:
        if changed:
            for slot in np.flatnonzero(pair < 0):
                p = next((p for p in range(n) if needs(p)), None)
                if p is None:
                    break
                first = env.reset(int(slot), tasks[p], start_seed(tasks[p], started[p]))
                if buf is None:
                    first = np.asarray(first)
                    buf = np.zeros((env.n, *first.shape), first.dtype)
                buf[slot] = first
                pair[slot], episode[slot], ret[slot], length[slot], slot_task[slot] = p, started[p], 0.0, 0, tasks[p]
                started[p] += 1
                running[p] += 1
            live = np.flatnonzero(pair >= 0)
            if live.size == 0:
                break
            live_tasks, per_pair, changed = slot_task[live], np.bincount(pair[live], minlength=n), False
        actions = algo.act_batch(buf[live], live_tasks, False, rng)
        obs, reward, terminated, truncated = env.step(live, actions)
        obs, reward = np.asarray(obs), np.asarray(reward, np.float64)
        bad = ~np.isfinite(reward)
        if obs.dtype.kind == "f":
            bad |= ~np.isfinite(obs.reshape(len(live), -1)).all(axis=1)
        steps += per_pair
        ret[live] += np.where(bad, 0.0, reward)
        length[live] += 1
        buf[live] = obs
        for row in np.flatnonzero(np.asarray(terminated) | np.asarray(truncated) | bad):
            slot = live[row]
            p = int(pair[slot])
            if bad[row]:
                what = nonfinite(float(reward[row]), obs[row])
                if stop_on_nonfinite:
                    raise NonFinite(f"task {tasks[p]}, step {int(length[slot])} of the episode: non-finite {what} "
                                    "(faults.on_nonfinite=stop)")
                done[p][int(episode[slot])] = None
            else:
                done[p][int(episode[slot])] = float(ret[slot])
            pair[slot] = -1
            running[p] -= 1
            changed = True
    for p, play in enumerate(plays):
        ordered = [done[p][j] for j in sorted(done[p])]
        play.returns = [r for r in ordered if r is not None]
        play.episodes, play.steps, play.skipped = len(ordered), int(steps[p]), ordered.count(None)
    return plays
