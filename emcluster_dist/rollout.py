"""Play a policy on a batch of environments with one forward pass per step: training episodes
(`TrainPlay`, the M-step's play in learners and collectors) and greedy evaluation (`play_greedy`,
the E-step)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from emcluster_dist.algorithms import Algorithm
from emcluster_dist.tasks.batch import BatchEnv, SerialBatchEnv
from emcluster_dist.types import NonFinite, Transition

# Called with every transition of training play; returns the metrics of each update it made.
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


def nonfinite(reward: float, obs) -> str | None:
    """What is NaN or inf in a step's reward or (float) observation, or None."""
    if not math.isfinite(reward):
        return f"reward {reward}"
    if isinstance(obs, np.ndarray) and obs.dtype.kind == "f" and not np.isfinite(obs).all():
        return "observation " + np.array2string(obs, threshold=8)
    return None


def _bad_rows(obs: np.ndarray, reward: np.ndarray) -> np.ndarray:
    """Which rows of a batch step have a NaN or inf reward or (float) observation."""
    bad = ~np.isfinite(reward)
    if obs.dtype.kind == "f":
        bad |= ~np.isfinite(obs.reshape(len(obs), -1)).all(axis=1)
    return bad


# ---------------------------------------------------------------- training play (the M-step)


@dataclass
class Played:
    """What one `TrainPlay.play` call played: env steps (a cut episode's bad step included), the
    (task, steps) runs in the order played, the returns of the episodes it finished, the episodes
    cut by a non-finite value, and the metrics of the updates made on the way."""

    steps: int
    task_steps: list[tuple[int, int]]
    returns: list[float]
    skipped: int
    metrics: MetricMeans


class TrainPlay:
    """`env.n` training environments of one policy, stepped together with one `act_batch` per step.

    Used as (a learner's M-step; a collector's rounds):
        play = TrainPlay(algo, make_batch_env(task_set, "train", n), stop_on_nonfinite)
        play.begin(sampler, rng)                                  # a new M-step
        got = play.play(budget, None, on_step, on_cut)            # whole episodes until `budget` steps
        got = play.play(1000, 1000, on_step, on_cut)              # a round: episodes in progress carry over
        got = play.play(0, None, on_step, on_cut)                 # finish them

    A free slot starts an episode on the sampler's next task; a slot's first episode on a task in an
    M-step is reseeded from the M-step's stream, later ones continue that environment's generator.
    `on_step` sees every transition in the order played (row by row within a step) and returns the
    metrics of the updates it made, so the algorithm's own schedule of updates per env step holds
    whatever the number of environments; with several, each transition carries its environment
    (`slot`), a frame replay's stream. A NaN or inf reward or observation raises NonFinite (naming
    task and step) or, without `stop_on_nonfinite`, cuts the episode: `on_cut(task, slot)` drops
    what the replay holds of it, and the bad step counts as played but is not learned from.
    """

    def __init__(self, algo: Algorithm, env: BatchEnv, stop_on_nonfinite: bool):
        self.algo, self.env, self.stop_on_nonfinite = algo, env, stop_on_nonfinite
        self.task = np.full(env.n, -1)          # -1: no episode in the slot
        self.ret = np.zeros(env.n)
        self.length = np.zeros(env.n, np.int64)
        self.obs: np.ndarray | None = None

    def begin(self, sampler, rng: np.random.Generator) -> None:
        """A new M-step: episodes in progress are dropped."""
        self.sampler, self.rng = sampler, rng
        self.seeded: set[tuple[int, int]] = set()
        self.task[:] = -1

    @property
    def in_progress(self) -> bool:
        return bool((self.task >= 0).any())

    @property
    def scalar(self) -> bool:
        """One slot of Python environments (the chain and the grid, `SerialBatchEnv`): stepped without
        numpy in between, which is most of a tabular step's cost."""
        return self.env.n == 1 and isinstance(self.env, SerialBatchEnv)

    def _start(self, slot: int) -> None:
        task = self.sampler.next_task()
        seed = int(self.rng.integers(2**31)) if (slot, task) not in self.seeded else None
        self.seeded.add((slot, task))
        first = self.env.reset(slot, task, seed)
        if self.scalar:
            self.obs = first
        else:
            first = np.asarray(first)
            if self.obs is None:
                self.obs = np.zeros((self.env.n, *first.shape), first.dtype)
            self.obs[slot] = first
        self.task[slot], self.ret[slot], self.length[slot] = task, 0.0, 0

    def play(self, new_until: int, stop_at: int | None, on_step: StepHook,
             on_cut: Callable[[int, int | None], None] | None = None) -> Played:
        """Step the slots; free slots start episodes while fewer than `new_until` steps are played in
        this call; return once `stop_at` steps are played (None: once no episode is in progress)."""
        got = Played(0, [], [], 0, MetricMeans())
        (self._play_scalar if self.scalar else self._play_batch)(got, new_until, stop_at, on_step, on_cut)
        got.task_steps = [(task, n) for task, n in got.task_steps]
        return got

    def _play_batch(self, got: Played, new_until: int, stop_at: int | None, on_step: StepHook,
                    on_cut: Callable[[int, int | None], None] | None) -> None:
        while True:
            if got.steps < new_until:
                for slot in np.flatnonzero(self.task < 0):
                    self._start(int(slot))
            live = np.flatnonzero(self.task >= 0)
            if not live.size or (stop_at is not None and got.steps >= stop_at):
                return
            tasks = self.task[live]
            actions = self.algo.act_batch(self.obs[live], tasks, True, self.rng)
            obs, reward, terminated, truncated = self.env.step(live, actions)
            obs, reward = np.asarray(obs), np.asarray(reward, np.float64)
            bad = _bad_rows(obs, reward)
            discrete = self.obs.ndim == 1     # discrete observations: Python ints in the transitions
            for row, slot in enumerate(live):
                before, after = (self.obs[slot].item(), obs[row].item()) if discrete else (self.obs[slot].copy(), obs[row])
                self._record(got, int(slot), int(tasks[row]), before, actions[row].item() if actions.ndim == 1
                             else actions[row], float(reward[row]), after, bool(terminated[row]),
                             bool(truncated[row]), bool(bad[row]), on_step, on_cut)
                if self.task[slot] >= 0:
                    self.obs[slot] = obs[row]

    def _play_scalar(self, got: Played, new_until: int, stop_at: int | None, on_step: StepHook,
                     on_cut: Callable[[int, int | None], None] | None) -> None:
        """`play` for one slot of a Python environment: `act` is `act_batch` of one row (the same
        random draws), the environment's own step returns Python values."""
        while True:
            if got.steps < new_until and self.task[0] < 0:
                self._start(0)
            if self.task[0] < 0 or (stop_at is not None and got.steps >= stop_at):
                return
            task = int(self.task[0])
            action = self.algo.act(self.obs, task, True, self.rng)
            obs, reward, terminated, truncated, _ = self.env.current(0).step(action)
            reward = float(reward)
            self._record(got, 0, task, self.obs, action, reward, obs, bool(terminated), bool(truncated),
                         nonfinite(reward, obs) is not None, on_step, on_cut)
            self.obs = obs

    def _record(self, got: Played, slot: int, task: int, before, action, reward: float, after,
                terminated: bool, truncated: bool, bad: bool, on_step: StepHook,
                on_cut: Callable[[int, int | None], None] | None) -> None:
        """One slot's step into `got`: learned from (`on_step`) unless non-finite; an episode that
        ends (or is cut) frees its slot."""
        got.steps += 1
        if got.task_steps and got.task_steps[-1][0] == task:
            got.task_steps[-1][1] += 1
        else:
            got.task_steps.append([task, 1])
        writer = slot if self.env.n > 1 else None      # a frame replay's stream per environment (frame_replay.py)
        if bad:
            if self.stop_on_nonfinite:
                raise NonFinite(f"task {task}, step {int(self.length[slot]) + 1} of the episode: non-finite "
                                f"{nonfinite(reward, np.asarray(after))} (faults.on_nonfinite=stop)")
            if on_cut is not None:
                on_cut(task, writer)
            self.task[slot] = -1
            got.skipped += 1
            return
        for m in on_step(Transition(before, action, reward, after, terminated, truncated, task, writer)):
            got.metrics.add(m)
        self.ret[slot] += reward
        self.length[slot] += 1
        if terminated or truncated:
            self.sampler.record(task, int(self.length[slot]))
            got.returns.append(float(self.ret[slot]))
            self.task[slot] = -1


# ---------------------------------------------------------------- batched greedy play (the E-step)


@dataclass
class PairPlay:
    """What greedy play gave on one task: complete episodes' returns (in episode order), all episodes
    played, steps (a cut episode's bad step included), episodes cut by a non-finite value, and every
    episode's return in order with NaN for a cut one (`by_episode`, what a racing E-step pairs)."""

    returns: list[float]
    episodes: int
    steps: int
    skipped: int
    by_episode: list[float] = field(default_factory=list)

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
                rng: np.random.Generator, *, episodes: int | None, step_budget: int | Sequence[int] | None = None,
                min_episodes: int = 0, stop_on_nonfinite: bool = True, ahead: bool = False) -> list[PairPlay]:
    """Greedy episodes of `algo` on each of `tasks`, all on `env`'s slots at once: `episodes` per task,
    or (with `step_budget`, one for all or one per task) whole episodes, one at a time per task, until
    that many steps and at least `min_episodes` episodes.

    Each step runs one forward pass (`algo.act_batch`) for every live slot. A slot whose episode ends
    starts the next episode of the first task (in `tasks` order) that still needs one; episode j of
    `task` starts from `start_seed(task, j)`, the same for every policy (common random numbers).
    An environment that steps in threads of its own (`send`/`recv`, Atari) is played in two lanes
    (even and odd slots): one lane's environments step while the other lane's forward pass runs.
    A NaN or inf reward or observation raises NonFinite (naming task and step) or, without
    `stop_on_nonfinite`, cuts that episode: its bad step is counted, its return is not.

    With a step budget and `ahead`, a slot that no pair needs yet plays the next episode of a pair
    that will likely need it before one-at-a-time play would know: a pair whose started episodes,
    the running ones taken at least as long as its done ones' mean (with none done, all pairs' done
    ones; with none at all, nothing is played ahead: speculation costs the CPU it plays on), fall
    short of its budget, the most short first. An episode found not needed (those before it
    reached the budget and `min_episodes`) is dropped, running or done, so a pair's score counts
    the same episodes as one-at-a-time play, the shortest prefix that reaches the budget, while
    slots that would idle beside the slowest pairs play on. Which slots play together changes the
    action draws, so scores differ from `ahead` false; they stay a function of the arguments.
    """
    n = len(tasks)
    plays = [PairPlay([], 0, 0, 0) for _ in range(n)]
    budgets = None if step_budget is None else \
        np.broadcast_to(np.asarray(step_budget, np.int64), (n,))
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
    threaded = hasattr(env, "send") and env.n > 1
    lanes = [np.arange(0, env.n, 2), np.arange(1, env.n, 2)] if threaded else [np.arange(env.n)]

    ahead = ahead and step_budget is not None
    lengths: list[list[int]] = [[] for _ in range(n)]     # ahead: steps of each started episode so far
    total = np.zeros(n, np.int64)                            # ahead: their sum

    def before(p: int, j: int) -> int:
        """Steps of pair p's episodes 0..j-1 so far: a lower bound until they are done."""
        return int(total[p]) if j == len(lengths[p]) else sum(lengths[p][:j])

    def may_need(p: int, j: int) -> bool:
        return j < min_episodes or total[p] < budgets[p] or before(p, j) < budgets[p]

    def needs(p: int) -> bool:
        """Whether one-at-a-time play surely plays pair p's next episode now (ahead: all before it
        are done; a dropped one is neither running nor done, and the pair is past its budget then)."""
        if step_budget is None:
            return started[p] < episodes
        if ahead:
            return started[p] < min_episodes or (running[p] == 0 and total[p] < budgets[p])
        return running[p] == 0 and (steps[p] < budgets[p] or started[p] < min_episodes)

    done_steps = np.zeros(n, np.int64)                       # ahead: steps of the done episodes
    done_count = np.zeros(n, np.int64)

    def expected_short(p: int, prior: float | None) -> float:
        """Budget pair p would have left after its started episodes, the running ones expected to
        last as long as its done ones' mean (else `prior`); -inf with nothing to expect from."""
        mean = done_steps[p] / done_count[p] if done_count[p] else prior
        if mean is None or not may_need(p, started[p]):
            return -math.inf
        return float(budgets[p] - done_steps[p] - np.maximum(length[pair == p], mean).sum())

    def pick() -> int | None:
        p = next((p for p in range(n) if needs(p)), None)
        if p is not None or not ahead:
            return p
        prior = done_steps.sum() / done_count.sum() if done_count.any() else None
        left, p = max((expected_short(p, prior), -p) for p in range(n))
        return -p if left > 0 else None

    def refill(lane: np.ndarray) -> None:
        nonlocal buf
        if ahead:                          # drop the episodes found not needed
            for slot in lane[pair[lane] >= 0]:
                if not may_need(int(pair[slot]), int(episode[slot])):
                    running[pair[slot]] -= 1
                    pair[slot] = -1
        for slot in lane[pair[lane] < 0]:
            p = pick()
            if p is None:
                return
            first = env.reset(int(slot), tasks[p], start_seed(tasks[p], started[p]))
            if buf is None:
                first = np.asarray(first)
                buf = np.zeros((env.n, *first.shape), first.dtype)
            buf[slot] = first
            pair[slot], episode[slot], ret[slot], length[slot], slot_task[slot] = p, started[p], 0.0, 0, tasks[p]
            started[p] += 1
            running[p] += 1
            if ahead:
                lengths[p].append(0)

    def finish(live: np.ndarray, out) -> None:
        obs, reward, terminated, truncated = out
        obs, reward = np.asarray(obs), np.asarray(reward, np.float64)
        bad = _bad_rows(obs, reward)
        steps[:] += np.bincount(pair[live], minlength=n)
        ret[live] += np.where(bad, 0.0, reward)
        length[live] += 1
        buf[live] = obs
        if ahead:
            for slot in live:
                lengths[pair[slot]][episode[slot]] = int(length[slot])
            total[:] += np.bincount(pair[live], minlength=n)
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
            if ahead:
                done_steps[p] += length[slot]
                done_count[p] += 1

    pending: list[tuple[np.ndarray, tuple | None] | None] = [None] * len(lanes)
    while True:
        for k, lane in enumerate(lanes):
            if pending[k] is not None:
                live, out = pending[k]
                finish(live, env.recv(live) if out is None else out)
                pending[k] = None
            refill(lane)
            live = lane[pair[lane] >= 0]
            if live.size:
                actions = algo.act_batch(buf[live], slot_task[live], False, rng)
                if threaded:
                    env.send(live, actions)
                    pending[k] = (live, None)
                else:
                    pending[k] = (live, env.step(live, actions))
        if all(p is None for p in pending):
            break
    for p, play in enumerate(plays):
        if ahead:        # the shortest prefix of episodes one-at-a-time play would have played
            count = next((j + 1 for j in range(len(lengths[p]))
                          if j + 1 >= min_episodes and before(p, j + 1) >= budgets[p]), len(lengths[p]))
            done[p] = {j: r for j, r in done[p].items() if j < count}
            steps[p] = before(p, count)
        ordered = [done[p][j] for j in sorted(done[p])]
        play.returns = [r for r in ordered if r is not None]
        play.episodes, play.steps, play.skipped = len(ordered), int(steps[p]), ordered.count(None)
        play.by_episode = [math.nan if r is None else r for r in ordered]
    return plays
