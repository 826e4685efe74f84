"""The corner grid world (paper A.1 and Figure 1; reference code section 1.2).

A size x size grid, start at the centre, one goal cell per task (by default
three per corner). Observation x + size*y; actions 0 = x+1, 1 = y+1, 2 = x-1,
3 = y-1; moves into a wall leave the agent in place. Reaching the goal pays
`goal_reward` and terminates; every other step pays 1/euclidean distance to
the goal. The time limit truncates (the reference code treated it as
terminal); evaluation episodes are cut at 7 steps by default, as in the
reference code.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from emcluster_dist.config.fields import ConfigError, bounded, listed, distinct
from emcluster_dist.tasks.base import Mode, optimal_return

# The paper's corner grid: three goals per corner, in the reference code's task order.
CORNER_GOALS_7 = [[0, 0], [1, 0], [0, 1], [0, 6], [1, 6], [0, 5],
                  [6, 6], [5, 6], [6, 5], [6, 0], [5, 0], [6, 1]]


@dataclass
class CornerGridTasks:
    """The corner grid world: start at the centre, one goal cell per task (paper A.1; reference 1.2)."""

    kind: Literal["corner_grid"] = "corner_grid"
    size: int = bounded(7, ge=2, le=1000)
    """Edge length of the square grid."""
    start: list[int] | None = None
    """Start cell [x, y]; null means the centre."""
    goals: list[list[int]] = listed(CORNER_GOALS_7)
    """Goal cells [x, y], one task each, in task order."""
    goal_reward: float = 10.0
    """Reward on reaching the goal (which terminates the episode); other steps pay 1/euclidean distance."""
    train_max_steps: int = bounded(50, ge=1, le=10**7)
    """Time limit (truncation) of training episodes."""
    eval_max_steps: int = bounded(7, ge=1, le=10**7)
    """Time limit (truncation) of E-step evaluation episodes (reference code: 7)."""

    def check(self) -> None:
        cells = ([] if self.start is None else [("tasks.start", self.start)]) + [
            (f"tasks.goals[{i}]", g) for i, g in enumerate(self.goals)]
        for path, cell in cells:
            if len(cell) != 2:
                raise ConfigError(f"{path}: a cell is [x, y], got {cell!r}")
            if not all(0 <= c < self.size for c in cell):
                raise ConfigError(f"{path}: {cell!r} lies outside the {self.size}x{self.size} grid")
        if not self.goals:
            raise ConfigError("tasks.goals: needs at least one goal")
        start = [self.size // 2, self.size // 2] if self.start is None else self.start
        distinct("tasks.goals", self.goals)
        for i, g in enumerate(self.goals):
            if g == start:
                raise ConfigError(f"tasks.goals[{i}]: {g!r} is the start cell")

MOVES = ((1, 0), (0, 1), (-1, 0), (0, -1))


class CornerGridEnv(gym.Env):
    """One grid task: reach `goal` from `start`."""

    metadata = {"render_modes": []}

    def __init__(self, size: int, start: tuple[int, int], goal: tuple[int, int],
                 goal_reward: float, max_steps: int):
        self.size, self.start, self.goal = size, tuple(start), tuple(goal)
        self.goal_reward, self.max_steps = goal_reward, max_steps
        self.observation_space = spaces.Discrete(size * size)
        self.action_space = spaces.Discrete(4)
        self._pos = self.start
        self._t = 0

    def model(self, pos: tuple[int, int], action: int) -> tuple[tuple[int, int], float, bool]:
        """The deterministic dynamics: (next cell, reward, terminated)."""
        dx, dy = MOVES[action]
        last = self.size - 1
        pos = (min(max(pos[0] + dx, 0), last), min(max(pos[1] + dy, 0), last))
        if pos == self.goal:
            return pos, self.goal_reward, True
        return pos, 1.0 / math.hypot(pos[0] - self.goal[0], pos[1] - self.goal[1]), False

    def _obs(self) -> int:
        return self._pos[0] + self.size * self._pos[1]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._pos, self._t = self.start, 0
        return self._obs(), {}

    def step(self, action):
        self._pos, reward, terminated = self.model(self._pos, int(action))
        self._t += 1
        return self._obs(), reward, terminated, (not terminated) and self._t >= self.max_steps, {}


class CornerGridBatchEnv:
    """`n` grid slots in numpy (tasks/batch.py), equal step by step to CornerGridEnv."""

    def __init__(self, size: int, start: tuple[int, int], goals: list[tuple[int, int]], goal_reward: float,
                 max_steps: int, n: int):
        self.n, self.size, self.start = n, size, start
        self.goal_reward, self.max_steps = goal_reward, max_steps
        self._goals = np.array(goals, np.int64).reshape(-1, 2)
        self._moves = np.array(MOVES, np.int64)
        self.pos = np.tile(np.array(start, np.int64), (n, 1))
        self.t = np.zeros(n, np.int64)
        self.task = np.zeros(n, np.int64)

    def reset(self, slot: int, task: int, seed: int | None) -> int:
        self.pos[slot], self.t[slot], self.task[slot] = self.start, 0, task
        return self.start[0] + self.size * self.start[1]

    def step(self, slots: np.ndarray, actions: np.ndarray):
        goal = self._goals[self.task[slots]]
        pos = np.clip(self.pos[slots] + self._moves[np.asarray(actions, np.int64)], 0, self.size - 1)
        at_goal = (pos == goal).all(axis=1)
        with np.errstate(divide="ignore"):
            shaping = 1.0 / np.hypot(pos[:, 0] - goal[:, 0], pos[:, 1] - goal[:, 1])
        reward = np.where(at_goal, self.goal_reward, shaping)
        self.pos[slots] = pos
        self.t[slots] += 1
        return (pos[:, 0] + self.size * pos[:, 1], reward, at_goal,
                ~at_goal & (self.t[slots] >= self.max_steps))


class CornerGridTaskSet:
    """One task per goal cell, in the configured order."""

    kind = "corner_grid"
    envs_per_actor = 16        # runtime.envs_per_actor's default
    scalar_envs = True         # one slot plays the Python env (tasks/batch.make_batch_env)

    def __init__(self, cfg: CornerGridTasks):
        self.cfg = cfg
        self.start = (cfg.size // 2, cfg.size // 2) if cfg.start is None else tuple(cfg.start)
        self.goals = [tuple(g) for g in cfg.goals]
        self.names = tuple(f"goal_{x}_{y}" for x, y in self.goals)
        self.observation_space = spaces.Discrete(cfg.size * cfg.size)
        self.action_space = spaces.Discrete(4)

    def make_env(self, task: int, mode: Mode) -> CornerGridEnv:
        c = self.cfg
        return CornerGridEnv(c.size, self.start, self.goals[task], c.goal_reward,
                             c.train_max_steps if mode == "train" else c.eval_max_steps)

    def make_batch_env(self, mode: Mode, n: int) -> CornerGridBatchEnv:
        c = self.cfg
        return CornerGridBatchEnv(c.size, self.start, self.goals, c.goal_reward,
                                  c.train_max_steps if mode == "train" else c.eval_max_steps, n)

    def describe(self, task: int) -> str:
        x, y = self.goals[task]
        sx, sy = self.start
        return f"reach cell ({x}, {y}) from ({sx}, {sy}); {abs(x - sx) + abs(y - sy)} steps at least"

    def true_clusters(self) -> list[int]:
        """The natural grouping: each goal's nearest corner (ties to the first corner listed)."""
        last = self.cfg.size - 1
        corners = [(0, 0), (0, last), (last, last), (last, 0)]
        return [min(range(4), key=lambda c: abs(g[0] - corners[c][0]) + abs(g[1] - corners[c][1]))
                for g in self.goals]

    def optimal_return(self, task: int) -> float:
        env = self.make_env(task, "eval")
        return optimal_return(env.model, self.start, 4, env.max_steps)
