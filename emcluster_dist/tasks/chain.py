"""The 1-D chain (paper A.1; reference code section 1.1).

States 0..length-1, start in the middle, goal at the right end (50) or the
left end (0). Actions: 0 = left, 1 = right; walls clamp. Each step costs
`step_cost`; reaching the goal adds `goal_reward` and terminates. For a reward
period k > 0, standing on a position that is a multiple of k (other than the
goal) pays 1/|goal - pos|, negated on the wrong side of the start.

Deviation from the paper's text, following the reference code: the paper
says the reward comes "every k steps" and is otherwise 0, with no step cost
and no sign; the code ties it to lattice positions, charges 0.1 per step and
negates it on the wrong side, which makes left and right tasks asymmetric
(reference 1.1). The time limit truncates (the reference treated it as terminal).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from emcluster_dist.config.fields import ConfigError, bounded, distinct
from emcluster_dist.tasks.base import Mode, optimal_return


@dataclass
class ChainTasks:
    """The 1-D chain: start in the middle, the goal at one end (paper A.1; reference 1.1)."""

    kind: Literal["chain"] = "chain"
    length: int = bounded(51, ge=3, le=100_000)
    """Number of states; the two ends are the goals."""
    start: int | None = None
    """Start state; null means the middle, length // 2."""
    reward_periods: list[int] = bounded([16, 0, 2, 4, 8], ge=0)
    """One reward schedule per entry: k > 0 pays +-1/|goal - pos| at positions that are multiples of k; 0 pays only at the goal. Each schedule gives a right-goal and a left-goal task."""
    step_cost: float = bounded(0.1, ge=0.0)
    """Paid on every step (reference code; the paper's text omits it)."""
    goal_reward: float = 20.0
    """Added on reaching the goal."""
    train_max_steps: int = bounded(50, ge=1, le=10**7)
    """Time limit (truncation) of training episodes."""
    eval_max_steps: int = bounded(50, ge=1, le=10**7)
    """Time limit (truncation) of E-step evaluation episodes."""

    def check(self) -> None:
        start = self.length // 2 if self.start is None else self.start
        if not 0 < start < self.length - 1:
            raise ConfigError(f"tasks.start: must lie strictly between the goals 0 and {self.length - 1}, got {start}")
        if not self.reward_periods:
            raise ConfigError("tasks.reward_periods: needs at least one schedule")
        distinct("tasks.reward_periods", self.reward_periods)


class ChainEnv(gym.Env):
    """One chain task: a goal end and a reward period."""

    metadata = {"render_modes": []}

    def __init__(self, length: int, start: int, right_goal: bool, period: int,
                 step_cost: float, goal_reward: float, max_steps: int):
        self.length, self.start, self.period = length, start, period
        self.goal = length - 1 if right_goal else 0
        self.step_cost, self.goal_reward, self.max_steps = step_cost, goal_reward, max_steps
        self.observation_space = spaces.Discrete(length)
        self.action_space = spaces.Discrete(2)
        self._pos = start
        self._t = 0

    def model(self, pos: int, action: int) -> tuple[int, float, bool]:
        """The deterministic dynamics: (next position, reward, terminated)."""
        pos = min(max(pos + (1 if action == 1 else -1), 0), self.length - 1)
        reward = -self.step_cost
        if pos == self.goal:
            return pos, reward + self.goal_reward, True
        if self.period > 0 and pos % self.period == 0:
            wrong_side = pos < self.start if self.goal > self.start else pos > self.start
            reward += (-1.0 if wrong_side else 1.0) / abs(self.goal - pos)
        return pos, reward, False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._pos, self._t = self.start, 0
        return self._pos, {}

    def step(self, action):
        self._pos, reward, terminated = self.model(self._pos, int(action))
        self._t += 1
        return self._pos, reward, terminated, (not terminated) and self._t >= self.max_steps, {}


class ChainBatchEnv:
    """`n` chain slots in numpy (tasks/batch.py), equal step by step to ChainEnv."""

    def __init__(self, length: int, start: int, tasks: list[tuple[bool, int]], step_cost: float,
                 goal_reward: float, max_steps: int, n: int):
        self.n, self.length, self.start = n, length, start
        self.step_cost, self.goal_reward, self.max_steps = step_cost, goal_reward, max_steps
        self._goals = np.array([length - 1 if right else 0 for right, _ in tasks])
        self._periods = np.array([k for _, k in tasks])
        self.pos = np.full(n, start)
        self.t = np.zeros(n, np.int64)
        self.task = np.zeros(n, np.int64)

    def reset(self, slot: int, task: int, seed: int | None) -> int:
        self.pos[slot], self.t[slot], self.task[slot] = self.start, 0, task
        return self.start

    def step(self, slots: np.ndarray, actions: np.ndarray):
        goal, period = self._goals[self.task[slots]], self._periods[self.task[slots]]
        pos = np.clip(self.pos[slots] + np.where(np.asarray(actions) == 1, 1, -1), 0, self.length - 1)
        at_goal = pos == goal
        lattice = (period > 0) & (pos % np.maximum(period, 1) == 0) & ~at_goal
        wrong_side = np.where(goal > self.start, pos < self.start, pos > self.start)
        distance = np.maximum(np.abs(goal - pos), 1)
        reward = np.where(at_goal, -self.step_cost + self.goal_reward,
                          np.where(lattice, -self.step_cost + np.where(wrong_side, -1.0, 1.0) / distance,
                                   -self.step_cost))
        self.pos[slots] = pos
        self.t[slots] += 1
        return pos, reward, at_goal, ~at_goal & (self.t[slots] >= self.max_steps)


class ChainTaskSet:
    """Tasks in reference order: for each reward period, the right goal then the left goal."""

    kind = "chain"
    envs_per_actor = 16        # runtime.envs_per_actor's default
    scalar_envs = True         # one slot plays the Python env (tasks/batch.make_batch_env)

    def __init__(self, cfg: ChainTasks):
        self.cfg = cfg
        self.start = cfg.length // 2 if cfg.start is None else cfg.start
        self.tasks = [(right, k) for k in cfg.reward_periods for right in (True, False)]
        self.names = tuple(f"{'right' if right else 'left'}_{f'k{k}' if k else 'goal_only'}"
                           for right, k in self.tasks)
        if len(set(self.names)) != len(self.names):
            # Two equal periods would give two tasks of one name; number them instead.
            self.names = tuple(f"{n}_{i}" for i, n in enumerate(self.names))
        self.observation_space = spaces.Discrete(cfg.length)
        self.action_space = spaces.Discrete(2)

    def make_env(self, task: int, mode: Mode) -> ChainEnv:
        right, k = self.tasks[task]
        c = self.cfg
        return ChainEnv(c.length, self.start, right, k, c.step_cost, c.goal_reward,
                        c.train_max_steps if mode == "train" else c.eval_max_steps)

    def make_batch_env(self, mode: Mode, n: int) -> ChainBatchEnv:
        c = self.cfg
        return ChainBatchEnv(c.length, self.start, self.tasks, c.step_cost, c.goal_reward,
                             c.train_max_steps if mode == "train" else c.eval_max_steps, n)

    def describe(self, task: int) -> str:
        right, k = self.tasks[task]
        end = f"right end ({self.cfg.length - 1})" if right else "left end (0)"
        pay = f"+-1/dist at multiples of {k}" if k else "reward only at the goal"
        return f"goal at the {end}, {pay}"

    def true_clusters(self) -> list[int]:
        """The natural grouping: 0 for right-goal tasks, 1 for left-goal tasks."""
        return [0 if right else 1 for right, _ in self.tasks]

    def optimal_return(self, task: int) -> float:
        env = self.make_env(task, "eval")
        return optimal_return(env.model, self.start, 2, env.max_steps)
