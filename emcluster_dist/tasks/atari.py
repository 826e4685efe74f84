"""Atari games through ale-py, with the protocol of Machado et al. (2018) as Dopamine runs it.

Per agent step: the action is repeated for `frame_skip` frames (ALE applies
sticky actions: with probability `sticky_actions` a frame repeats the previous
action instead); the rewards are summed; the last two grayscale frames are
max-pooled (flicker) and area-resized to `screen_size` squared; the newest
`frame_stack` such frames are the observation, zeros before the episode's
first frame. A lost life is not a terminal. Episodes are cut (truncated) after
`max_episode_steps` agent steps (27,000 = 108,000 frames, Dopamine's cap).
Rewards are the game's own, unclipped: clipping is the learner's business
(IQN's `reward_clip`), so every reported return is the raw score. Each game
keeps its minimal action set; `action_counts[task]` is its size.
"""
from __future__ import annotations

import functools

import re
from dataclasses import dataclass
from typing import Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from emcluster_dist.config.fields import ConfigError, bounded, listed, distinct
from emcluster_dist.tasks.base import Mode
from emcluster_dist.tasks.batch import SlotEnvs

# The paper's 12 games (A.4), in its order.
ATARI_12 = ["Alien", "Assault", "BankHeist", "ChopperCommand", "DemonAttack", "Jamesbond", "MsPacman", "Phoenix",
            "Riverraid", "SpaceInvaders", "WizardOfWor", "Zaxxon"]


@dataclass
class AtariTasks:
    """Atari games through ale-py with the Machado et al. / Dopamine protocol (paper A.4)."""

    kind: Literal["atari"] = "atari"
    games: list[str] = listed(ATARI_12)
    """ALE game ids (ALE/<id>-v5), one task each, in task order; default the paper's 12."""
    sticky_actions: float = bounded(0.25, ge=0.0, le=1.0)
    """Probability that a frame repeats the previous action (Machado et al. 2018)."""
    frame_skip: int = bounded(4, ge=1, le=64)
    """Frames per agent step; the last two are max-pooled."""
    screen_size: int = bounded(84, ge=8, le=1024)
    """Observations are grayscale frames area-resized to this size squared."""
    frame_stack: int = bounded(4, ge=1, le=64)
    """Frames per observation, newest last, zeros before the episode's first."""
    max_episode_steps: int = bounded(27_000, ge=1, le=10**7)
    """Agent steps per episode before it is cut (27,000 = 108,000 frames)."""

    def check(self) -> None:
        if not self.games:
            raise ConfigError("tasks.games: needs at least one game")
        distinct("tasks.games", self.games)


def area_weights(n_in: int, n_out: int) -> np.ndarray:
    """[n_out, n_in] averaging weights of an area resize: output cell i averages the input interval
    [i, i+1) * n_in / n_out, partial input cells weighted by their overlap (OpenCV's INTER_AREA)."""
    scale = n_in / n_out
    w = np.zeros((n_out, n_in), np.float32)
    for i in range(n_out):
        lo, hi = i * scale, (i + 1) * scale
        for j in range(int(np.floor(lo)), int(np.ceil(hi))):
            w[i, j] = min(hi, j + 1) - max(lo, j)
    return w / scale


def _ale():
    import ale_py

    ale_py.ALEInterface.setLoggerMode(ale_py.LoggerMode.Error)    # no start-up banner on every env
    gym.register_envs(ale_py)


class AtariEnv(gym.Env):
    """One game with the preprocessing above; observations are uint8 [frame_stack, size, size]."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, game: str, cfg: AtariTasks, render_mode: str | None = None):
        _ale()
        self.ale_env = gym.make(f"ALE/{game}-v5", frameskip=1, repeat_action_probability=cfg.sticky_actions,
                                obs_type="grayscale", full_action_space=False,
                                max_num_frames_per_episode=cfg.max_episode_steps * cfg.frame_skip + 1,
                                render_mode=render_mode)
        self.game, self.cfg = game, cfg
        self.render_mode = render_mode
        self.action_space = self.ale_env.action_space
        size = cfg.screen_size
        self.observation_space = spaces.Box(0, 255, (cfg.frame_stack, size, size), np.uint8)
        h, w = self.ale_env.observation_space.shape
        self._rows, self._cols = area_weights(h, size), area_weights(w, size).T.copy()
        self._stack = np.zeros((cfg.frame_stack, size, size), np.uint8)
        self._steps = 0

    def _frame(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        pooled = np.maximum(a, b).astype(np.float32)
        return np.clip(np.rint(self._rows @ pooled @ self._cols), 0, 255).astype(np.uint8)

    def _push(self, frame: np.ndarray) -> np.ndarray:
        self._stack[:-1] = self._stack[1:]
        self._stack[-1] = frame
        return self._stack.copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, info = self.ale_env.reset(seed=seed)
        self._stack[:] = 0
        self._steps = 0
        return self._push(self._frame(obs, obs)), info

    def step(self, action):
        total, terminated, truncated = 0.0, False, False
        last = prev = None
        info: dict = {}
        for _ in range(self.cfg.frame_skip):
            obs, reward, terminated, trunc, info = self.ale_env.step(int(action))
            total += float(reward)
            prev, last = last, obs
            if terminated or trunc:
                truncated = bool(trunc)
                break
        self._steps += 1
        if self._steps >= self.cfg.max_episode_steps and not terminated:
            truncated = True
        frame = self._frame(last, last if prev is None else prev)
        return self._push(frame), total, bool(terminated), truncated, info

    def render(self):
        return self.ale_env.render()

    def close(self):
        self.ale_env.close()


def rom_id(game: str) -> str:
    """ale-py's ROM id of a gymnasium game name: "MsPacman" -> "ms_pacman"."""
    return re.sub(r"(?<!^)(?=[A-Z])", "_", game).lower()


class AtariBatchEnv(SlotEnvs):
    """`n` slots of any of the games through ale-py's vector environment (C++: frame skip, max-pool,
    grayscale, area resize, frame stack, sticky actions), with the Machado settings of AtariEnv: no
    noop starts, no fire reset, no life-loss terminal, raw rewards, the same episode cap.

    Each slot holds one single-environment AtariVectorEnv per game it has played, each with its own
    worker thread: `step` sends every live slot's action before it waits for any, so the slots'
    emulators run in parallel on the node's cores; `send` and `recv` apart let the caller compute
    while they run (rollout.play_greedy's two lanes). Explicit resets only (a slot is reset before it is
    stepped again), so the vector env's autoreset never fires.
    """

    def __init__(self, games: tuple[str, ...], cfg: AtariTasks, n: int):
        _ale()
        super().__init__(n, self._make)
        self.games, self.cfg = games, cfg

    def _make(self, task: int):
        from ale_py.vector_env import AtariVectorEnv

        c = self.cfg
        return AtariVectorEnv(
            rom_id(self.games[task]), 1, num_threads=1, repeat_action_probability=c.sticky_actions,
            max_num_frames_per_episode=c.max_episode_steps * c.frame_skip, frameskip=c.frame_skip,
            stack_num=c.frame_stack, img_height=c.screen_size, img_width=c.screen_size, grayscale=True,
            maxpool=True, noop_max=0, use_fire_reset=False, episodic_life=False, reward_clipping=False)

    def reset(self, slot: int, task: int, seed: int | None) -> np.ndarray:
        obs, _ = self.start(slot, task).reset(seed=None if seed is None else np.array([seed]))
        return obs[0]

    def send(self, slots: np.ndarray, actions: np.ndarray) -> None:
        """Start a step of each of `slots`; their emulators run in their threads until `recv`."""
        for s, a in zip(slots, np.asarray(actions, np.int64)):
            self.current(int(s)).send(np.array([a]))

    def recv(self, slots: np.ndarray):
        """Wait for the steps `send` started: (observations, rewards, terminated, truncated), rows aligned."""
        out = [self.current(int(s)).recv() for s in slots]
        return (np.stack([o[0][0] for o in out]), np.array([float(o[1][0]) for o in out]),
                np.array([bool(o[2][0]) for o in out]), np.array([bool(o[3][0]) for o in out]))

    def step(self, slots: np.ndarray, actions: np.ndarray):
        self.send(slots, actions)
        return self.recv(slots)


@functools.lru_cache(maxsize=None)
def _action_count(game: str) -> int:
    """The size of `game`'s minimal action set, from an emulator started once per process (loading a
    ROM takes about 0.17 s; configs, plans and every actor of a process build task sets again)."""
    env = gym.make(f"ALE/{game}-v5", full_action_space=False)
    try:
        return int(env.action_space.n)
    finally:
        env.close()


class AtariTaskSet:
    """One task per game, in config order."""

    kind = "atari"
    envs_per_actor = 8         # runtime.envs_per_actor's default

    def __init__(self, cfg: AtariTasks):
        self.cfg = cfg
        self.names = tuple(cfg.games)
        _ale()
        counts = []
        for i, game in enumerate(cfg.games):
            try:
                counts.append(_action_count(game))
            except gym.error.Error as e:
                raise ConfigError(f"tasks.games[{i}]: {str(e).splitlines()[0]}") from None
        self.action_counts = tuple(counts)
        size = cfg.screen_size
        self.observation_space = spaces.Box(0, 255, (cfg.frame_stack, size, size), np.uint8)
        self.action_space = spaces.Discrete(max(counts))   # the largest set; game t uses actions < action_counts[t]

    def make_env(self, task: int, mode: Mode, render_mode: str | None = None) -> AtariEnv:
        return AtariEnv(self.cfg.games[task], self.cfg, render_mode)

    def make_batch_env(self, mode: Mode, n: int) -> AtariBatchEnv:
        return AtariBatchEnv(self.names, self.cfg, n)

    def describe(self, task: int) -> str:
        return (f"{self.cfg.games[task]}: {self.action_counts[task]} actions, sticky {self.cfg.sticky_actions:g}, "
                f"frame skip {self.cfg.frame_skip}, cap {self.cfg.max_episode_steps:,} steps")

    def true_clusters(self) -> list[int] | None:
        return None

    def optimal_return(self, task: int) -> float | None:
        return None
