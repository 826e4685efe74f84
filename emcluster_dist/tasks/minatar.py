"""MinAtar (Young and Tian 2019): five Atari games as 10x10 grids of C boolean channels, through the
`minatar` package's gymnasium environments (GPL-3.0, so the optional extra `minatar`:
`pip install 'emcluster_dist[minatar]'`; `make install` has it).

Per agent step the package applies sticky actions (`sticky_actions`: with that probability the
previous action repeats; its default 0.1) and, with `difficulty_ramping` (its default), the games
speed up as they go. No frame skip: a MinAtar "frame" is an agent step, so the MinAtar paper's 1M and
5M frames are agent steps. Each game keeps its minimal action set (the package's v1 environments);
`action_counts[task]` is its size, and IQN has a head of that many outputs per game.

The observation is the game's [10, 10, C] state, channels first and padded with empty channels to the
most any listed game has (Seaquest's 10), laid out as one uint8 frame of [C_max * 10, 10] with 255
for a set cell: a stack of one frame, so the frame replay (frame_replay.py) stores each state once
and IQN's "minatar" torso reshapes it back to [C_max, 10, 10]. Episodes are cut (truncated) after
`max_episode_steps` agent steps. Rewards are the game's own (a point per kill, ring, fish or lane).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from emcluster_dist.config.fields import ConfigError, bounded, listed, distinct
from emcluster_dist.tasks.base import Mode

GAMES = {"asterix": ("Asterix", 4), "breakout": ("Breakout", 4), "freeway": ("Freeway", 7),
         "seaquest": ("Seaquest", 10), "space_invaders": ("SpaceInvaders", 6)}     # game -> (gym name, channels)
SIZE = 10


@dataclass
class MinAtarTasks:
    """MinAtar's games through its gymnasium environments (the `minatar` package, an optional extra)."""

    kind: Literal["minatar"] = "minatar"
    games: list[str] = listed(list(GAMES))
    """MinAtar games, one task each, in task order: asterix, breakout, freeway, seaquest, space_invaders."""
    sticky_actions: float = bounded(0.1, ge=0.0, le=1.0)
    """Probability that a step repeats the previous action (the package's default, 0.1)."""
    difficulty_ramping: bool = True
    """The games speed up as they go (the package's default)."""
    max_episode_steps: int = bounded(10_000, ge=1, le=10**7)
    """Agent steps per episode before it is cut."""

    def check(self) -> None:
        if not self.games:
            raise ConfigError("tasks.games: needs at least one game")
        distinct("tasks.games", self.games)
        unknown = [g for g in self.games if g not in GAMES]
        if unknown:
            raise ConfigError(f"tasks.games: unknown MinAtar game {unknown[0]!r} (known: {', '.join(GAMES)})")
        if len(set(self.games)) != len(self.games):
            raise ConfigError(f"tasks.games: a game is listed twice in {self.games}")


def _minatar():
    try:
        import minatar.gym
    except ImportError:
        raise ConfigError("tasks.kind: minatar needs the optional extra (pip install 'emcluster_dist[minatar]'; "
                          "make install has it)") from None
    if "MinAtar/Breakout-v1" not in gym.registry:
        minatar.gym.register_envs()


class MinAtarEnv(gym.Env):
    """One game; observations uint8 [1, channels * 10, 10] (see the module's docstring)."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, game: str, cfg: MinAtarTasks, channels: int, render_mode: str | None = None):
        _minatar()
        self.game, self.cfg, self.channels = game, cfg, channels
        self.env = gym.make(f"MinAtar/{GAMES[game][0]}-v1", sticky_action_prob=cfg.sticky_actions,
                            difficulty_ramping=cfg.difficulty_ramping, render_mode=render_mode,
                            disable_env_checker=True).unwrapped
        self.render_mode = render_mode
        self.action_space = self.env.action_space
        self.observation_space = spaces.Box(0, 255, (1, channels * SIZE, SIZE), np.uint8)
        self._steps = 0

    def _obs(self, state: np.ndarray) -> np.ndarray:
        out = np.zeros((self.channels, SIZE, SIZE), np.uint8)
        out[:state.shape[2]] = np.moveaxis(state, 2, 0) * np.uint8(255)
        return out.reshape(1, self.channels * SIZE, SIZE)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        state, info = self.env.reset(seed=seed)
        self._steps = 0
        return self._obs(state), info

    def step(self, action):
        state, reward, terminated, _, info = self.env.step(int(action))
        self._steps += 1
        truncated = self._steps >= self.cfg.max_episode_steps and not terminated
        return self._obs(state), float(reward), bool(terminated), truncated, info

    def render(self):
        return self.env.render()


class MinAtarTaskSet:
    """One task per game, in config order."""

    kind = "minatar"
    envs_per_actor = 16        # runtime.envs_per_actor's default: a step is tens of microseconds

    def __init__(self, cfg: MinAtarTasks):
        _minatar()
        self.cfg = cfg
        self.names = tuple(cfg.games)
        self.channels = max(GAMES[g][1] for g in cfg.games)
        counts = []
        for game in cfg.games:
            env = gym.make(f"MinAtar/{GAMES[game][0]}-v1", disable_env_checker=True)
            counts.append(int(env.action_space.n))
            env.close()
        self.action_counts = tuple(counts)
        self.observation_space = spaces.Box(0, 255, (1, self.channels * SIZE, SIZE), np.uint8)
        self.action_space = spaces.Discrete(max(counts))   # the largest set; game t uses actions < action_counts[t]

    def make_env(self, task: int, mode: Mode, render_mode: str | None = None) -> MinAtarEnv:
        return MinAtarEnv(self.cfg.games[task], self.cfg, self.channels, render_mode)

    def describe(self, task: int) -> str:
        game = self.cfg.games[task]
        return (f"MinAtar {GAMES[game][0]}: {GAMES[game][1]} channels, {self.action_counts[task]} actions, "
                f"sticky {self.cfg.sticky_actions:g}, cap {self.cfg.max_episode_steps:,} steps")

    def true_clusters(self) -> list[int] | None:
        return None

    def optimal_return(self, task: int) -> float | None:
        return None


# game: (random play's mean return, the MinAtar paper's DQN at 1M frames, at 5M frames). Random play:
# uniform actions over the minimal set, sticky 0.1, difficulty ramping, 200 episodes per game
# (`emcluster bench minatar --repeats 10`, docs/results.md). DQN: read from the MinAtar paper's
# learning curves (Young and Tian 2019, Figure 2), to about one point.
REFERENCE_SCORES: dict[str, tuple[float, float, float]] = {
    "asterix": (0.640, 11.0, 17.0), "breakout": (0.330, 9.0, 10.0), "freeway": (0.390, 48.0, 50.0),
    "seaquest": (0.100, 1.0, 20.0), "space_invaders": (3.810, 30.0, 43.0),
}


def dqn_normalised(game: str, score: float) -> float | None:
    """(score - random) / (DQN at 1M frames - random) for a MinAtar game, else None: 0 is random play,
    1 the MinAtar paper's DQN after 1M frames."""
    if game not in REFERENCE_SCORES:
        return None
    random, dqn, _ = REFERENCE_SCORES[game]
    return (score - random) / (dqn - random)
