"""Batched environments: B slots of one task set, stepped together, each slot on any of its tasks.

The evaluators (and the learners and collectors that play) step all their live
slots at once and act on them with one forward pass. A slot starts an episode
on a task with its own seed and is stepped only while it is live, so a caller
can keep some slots idle and refill others as their episodes end:

    env = make_batch_env(task_set, "eval", n=16)
    obs = env.reset(slot=0, task=3, seed=1234)           # one slot's first observation
    obs, reward, terminated, truncated = env.step(slots, actions)   # rows aligned with `slots`

The chain, the corner grid and the pendulum have native numpy dynamics over
all slots (ChainBatchEnv, ...; tests hold them equal, step by step, to the
single-environment classes that the env checker and rendering use). Atari
goes through ale-py's vector environment (tasks/atari.py); the Box2D walkers
through `SerialBatchEnv`, one gymnasium environment per slot and task, which
is what gymnasium's SyncVectorEnv does too (its autoreset cannot step a
subset of its environments or reseed one of them alone).
"""
from __future__ import annotations

from typing import Any, Callable, Protocol

import numpy as np

from emcluster_dist.tasks.base import Mode


class BatchEnv(Protocol):
    """`n` environment slots; `obs_dtype` and `obs_shape` are one slot's observation's."""

    n: int

    def reset(self, slot: int, task: int, seed: int | None) -> Any:
        """Start an episode on `task` in `slot` (the environment's generator seeded with `seed`); its first observation."""
        ...

    def step(self, slots: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One step of each of `slots` (live ones only): (observations, rewards, terminated, truncated), rows aligned."""
        ...


class SlotEnvs:
    """One environment per (slot, task), made by `make(task)` when the slot first plays the task and
    kept for its later episodes; `current(slot)` is the one of the slot's last `start`."""

    def __init__(self, n: int, make: Callable[[int], Any]):
        self.n, self._make = n, make
        self._envs: dict[tuple[int, int], Any] = {}
        self._task = [-1] * n

    def env(self, slot: int, task: int):
        env = self._envs.get((slot, task))
        if env is None:
            env = self._envs[slot, task] = self._make(task)
        return env

    def start(self, slot: int, task: int):
        """`slot`'s environment for `task`, which its next steps go to."""
        self._task[slot] = task
        return self.env(slot, task)

    def current(self, slot: int):
        return self._envs[slot, self._task[slot]]

    def close(self) -> None:
        for env in self._envs.values():
            env.close()


class SerialBatchEnv(SlotEnvs):
    """Any task set's environments, one per (slot, task), stepped one after another."""

    def __init__(self, task_set, mode: Mode, n: int):
        super().__init__(n, lambda task: task_set.make_env(task, mode))
        self.task_set, self.mode = task_set, mode

    def reset(self, slot: int, task: int, seed: int | None):
        obs, _ = self.start(slot, task).reset(seed=seed)
        return obs

    def step(self, slots: np.ndarray, actions: np.ndarray):
        out = [self.current(int(s)).step(a) for s, a in zip(slots, actions)]
        obs = np.stack([np.asarray(o[0]) for o in out])
        return (obs, np.array([float(o[1]) for o in out]), np.array([bool(o[2]) for o in out]),
                np.array([bool(o[3]) for o in out]))


def make_batch_env(task_set, mode: Mode, n: int) -> BatchEnv:
    """`n` slots of `task_set`: its own batched dynamics where it has them, else `SerialBatchEnv`.

    A task set whose single environments are plain Python (`scalar_envs`: the chain, the grid) gets
    them for one slot: numpy's per-call cost is most of such a step at one row, and TrainPlay steps a
    one-slot `SerialBatchEnv` without arrays (about 4x faster for tabular training, docs/results.md)."""
    make = getattr(task_set, "make_batch_env", None)
    if make is None or (n == 1 and getattr(task_set, "scalar_envs", False)):
        return SerialBatchEnv(task_set, mode, n)
    return make(mode, n)
