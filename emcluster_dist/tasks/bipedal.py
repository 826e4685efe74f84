"""BipedalWalker task sets (paper A.3; reference code sections 1.4 and 1.5): track and field, and
leg length x obstacles, on gymnasium's Box2D BipedalWalker.

`WalkerEnv` is gymnasium's walker with three things made configurable: the
body (the length of both leg segments, `leg_length` in gymnasium's 1/30 m
units: its own walker has 34), the terrain (flat, with rectangular stumps
where the task puts them) and the reward (one of the `REWARDS` below). The
observation (24 numbers: hull angle and velocities, joints, contacts, 10 lidar
readings; no position) and the action (4 motor commands in [-1, 1]) are
gymnasium's. Every task pays an energy cost of `energy_cost * 80 * sum |a_i|`
per step, and a fall (the hull touches the ground, or the walker leaves the
course to the left) ends the episode with `-fall_penalty`.

Choices where the paper and the reference code differ (docs/deviations.md):
- High jump: the paper pays "y - |x|" on landing; the reference code paid the
  landing height minus the *x* of the last ground contact (a mix-up of
  variables). Here a landing after a flight (both lower legs off the ground)
  pays the flight's peak hull height above the take-off height, minus the
  distance from the start |x - x_start|: jumping up, in place.
- Stumps: the reference code drew random heights (N(h, 0.1) terrain steps)
  and random hurdle spacing, and its "no obstacle" tasks still had bumps of
  2-6 cm (a height of 0.0 was not None). Here stumps are exactly where the
  config puts them, all of the configured height, and a task without
  obstacles is flat.
- Hurdles: 1 m tall every 4 m (the paper's "height of 1 every 4 units", in
  meters; the reference code's were 1 m tall, 5.6-7.9 m apart at random).
- Leg obstacles: 0.25 m tall (the reference code's mean; the paper says
  "height 1"), 2 or 4 m apart.
"""
from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Literal

import Box2D
import numpy as np
from Box2D.b2 import fixtureDef, polygonShape
from gymnasium.envs.box2d import bipedal_walker as bw

from emcluster_dist.config.fields import ConfigError, bounded, distinct, listed
from emcluster_dist.tasks.base import Mode

# BipedalWalker geometry in meters: gymnasium's terrain step is 14/30 m, the walker starts at 4.67 m,
# gymnasium's course ends at 88.67 m (190 steps).
_STEP_M = 14 / 30
_COURSE_M = 190 * _STEP_M
TRACK_EVENTS = ("high_jump", "long_jump", "sprint", "medium_run", "marathon", "hurdles")


@dataclass
class BipedalTrackTasks:
    """BipedalWalker track and field (paper A.3; reference 1.4): different rewards, one body, flat ground."""

    kind: Literal["bipedal_track"] = "bipedal_track"
    tasks: list[str] = listed(["high_jump", "long_jump", "sprint", "medium_run", "marathon", "hurdles"])
    """Which events, in task order (each at most once): high_jump, long_jump, sprint, medium_run, marathon, hurdles."""
    leg_length: float = bounded(45.0, gt=0.0)
    """Length of each leg segment in gymnasium's 1/30 m units (its own walker: 34; the paper: 45)."""
    long_jump_finish: float = bounded(0.3 * _COURSE_M, gt=0.0)
    """x (m) that ends a long-jump episode (reference code: 0.3 of the course, 26.6 m)."""
    sprint_finish: float = bounded(0.3 * _COURSE_M, gt=0.0)
    """x (m) of the sprint's finish line (0.3 of the course, 26.6 m)."""
    medium_run_finish: float = bounded(0.5 * _COURSE_M, gt=0.0)
    """x (m) of the medium run's finish line (44.3 m)."""
    marathon_finish: float = bounded(_COURSE_M, gt=0.0)
    """x (m) of the marathon's and the hurdles' finish line (the whole course, 88.67 m)."""
    hurdle_height: float = bounded(1.0, gt=0.0)
    """Height of a hurdle (m)."""
    hurdle_width: float = bounded(_STEP_M, gt=0.0)
    """Width of a hurdle (m; one terrain step)."""
    hurdle_spacing: float = bounded(4.0, gt=0.0)
    """Ground between two hurdles (m)."""
    first_hurdle: float = bounded(20 * _STEP_M, gt=0.0)
    """x (m) of the first hurdle's left edge (the end of the start pad, 9.33 m)."""
    energy_cost: float = bounded(3.5e-4, ge=0.0)
    """Energy cost c: each step pays c * 80 * sum |a_i| (paper: 3.5e-4)."""
    marathon_energy_cost: float = bounded(3.5e-4, ge=0.0)
    """The marathon's energy cost (the reference code used 6.5e-4; the paper names 3.5e-4)."""
    fall_penalty: float = bounded(100.0, ge=0.0)
    """A fall (hull on the ground, or leaving the course to the left) ends the episode with -this."""
    train_max_steps: int = bounded(2000, ge=1, le=10**7)
    """Time limit (truncation) of training episodes."""
    eval_max_steps: int = bounded(2000, ge=1, le=10**7)
    """Time limit (truncation) of E-step evaluation episodes."""

    def check(self) -> None:
        if not self.tasks:
            raise ConfigError("tasks.tasks: needs at least one event")
        unknown = [e for e in self.tasks if e not in TRACK_EVENTS]
        if unknown:
            raise ConfigError(f"tasks.tasks: unknown event {unknown[0]!r} (known: {', '.join(TRACK_EVENTS)})")
        distinct("tasks.tasks", self.tasks)


@dataclass
class BipedalLegsTasks:
    """BipedalWalker leg length x obstacles (paper A.3; reference 1.5): gymnasium's reward, different bodies and stumps."""

    kind: Literal["bipedal_legs"] = "bipedal_legs"
    leg_lengths: list[float] = bounded([25.0, 35.0, 45.0], gt=0.0)
    """Leg segment lengths (1/30 m units); each is tried with every obstacle spacing."""
    obstacle_spacings: list[float] = bounded([0.0, 2.0, 4.0], ge=0.0)
    """Ground between two stumps (m), one task each per leg length; 0 is flat ground with no stump."""
    obstacle_height: float = bounded(0.25, gt=0.0)
    """Height of a stump (m)."""
    obstacle_width: float = bounded(_STEP_M, gt=0.0)
    """Width of a stump (m; one terrain step)."""
    first_obstacle: float = bounded(20 * _STEP_M, gt=0.0)
    """x (m) of the first stump's left edge (the end of the start pad)."""
    finish_x: float = bounded(_COURSE_M, gt=0.0)
    """x (m) that ends an episode (gymnasium's finish line, 88.67 m)."""
    energy_cost: float = bounded(3.5e-4, ge=0.0)
    """Energy cost c: each step pays c * 80 * sum |a_i| (gymnasium's own 3.5e-4)."""
    fall_penalty: float = bounded(100.0, ge=0.0)
    """A fall ends the episode with -this (gymnasium: 100)."""
    train_max_steps: int = bounded(2000, ge=1, le=10**7)
    """Time limit (truncation) of training episodes."""
    eval_max_steps: int = bounded(2000, ge=1, le=10**7)
    """Time limit (truncation) of E-step evaluation episodes."""

    def check(self) -> None:
        if not self.leg_lengths or not self.obstacle_spacings:
            raise ConfigError("tasks.leg_lengths, tasks.obstacle_spacings: each needs at least one value")
        distinct("tasks.leg_lengths", self.leg_lengths)
        distinct("tasks.obstacle_spacings", self.obstacle_spacings)


START_X = bw.TERRAIN_STEP * bw.TERRAIN_STARTPAD / 2            # where the hull starts (4.67 m)
COURSE_END = (bw.TERRAIN_LENGTH - bw.TERRAIN_GRASS) * bw.TERRAIN_STEP   # gymnasium's finish line (88.67 m)
REWARDS = ("standard", "high_jump", "long_jump", "run")


def _leg_fixture(width: float, height: float, like) -> fixtureDef:
    return fixtureDef(shape=polygonShape(box=(width / 2, height / 2)), density=like.density,
                      restitution=like.restitution, categoryBits=like.filter.categoryBits,
                      maskBits=like.filter.maskBits)


@contextlib.contextmanager
def _legs_of_length(leg_length: float):
    """gymnasium builds the walker from module constants at reset: swap in this body's legs for that call."""
    saved = bw.LEG_H, bw.LEG_FD, bw.LOWER_FD
    h = leg_length / bw.SCALE
    bw.LEG_H = h
    bw.LEG_FD = _leg_fixture(bw.LEG_W, h, saved[1])
    bw.LOWER_FD = _leg_fixture(0.8 * bw.LEG_W, h, saved[2])
    try:
        yield
    finally:
        bw.LEG_H, bw.LEG_FD, bw.LOWER_FD = saved


class WalkerEnv(bw.BipedalWalker):
    """One walker task: body, stumps, reward, finish line and time limit.

    `stumps` are (x of the left edge, width, height) in meters. `finish_x`
    ends the episode (terminated) once the hull passes it; gymnasium's own
    finish at the end of the course also applies.
    """

    def __init__(self, reward: str, leg_length: float, stumps: list[tuple[float, float, float]],
                 finish_x: float, energy_cost: float, fall_penalty: float, max_steps: int,
                 render_mode: str | None = None):
        if reward not in REWARDS:
            raise ValueError(f"unknown walker reward {reward!r} (known: {', '.join(REWARDS)})")
        super().__init__(render_mode=render_mode)
        self.reward_kind, self.leg_length, self.stumps = reward, float(leg_length), list(stumps)
        self.finish_x, self.energy_cost, self.fall_penalty = float(finish_x), float(energy_cost), float(fall_penalty)
        self.max_steps = int(max_steps)

    # ---------------------------------------------------------------- world

    def _generate_terrain(self, hardcore):
        """Flat ground over the whole course, plus the task's stumps (static boxes standing on it)."""
        y = bw.TERRAIN_HEIGHT
        self.terrain, self.terrain_poly = [], []
        self.terrain_x = [i * bw.TERRAIN_STEP for i in range(bw.TERRAIN_LENGTH)]
        self.terrain_y = [y] * bw.TERRAIN_LENGTH
        for x, width, height in self.stumps:
            poly = [(x, y), (x + width, y), (x + width, y + height), (x, y + height)]
            self.fd_polygon.shape.vertices = poly
            t = self.world.CreateStaticBody(fixtures=self.fd_polygon)
            t.color1, t.color2 = (255, 255, 255), (153, 153, 153)
            self.terrain.append(t)
        for i in range(bw.TERRAIN_LENGTH - 1):
            poly = [(self.terrain_x[i], y), (self.terrain_x[i + 1], y)]
            self.fd_edge.shape.vertices = poly
            t = self.world.CreateStaticBody(fixtures=self.fd_edge)
            t.color1 = t.color2 = (76, 255 if i % 2 == 0 else 204, 76)
            self.terrain.append(t)
            self.terrain_poly.append((poly + [(poly[1][0], 0), (poly[0][0], 0)], (102, 153, 76)))
        self.terrain.reverse()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        # a flight starts only after a first ground contact (the walker is dropped in at reset)
        self._grounded = self._flying = False
        self._contact_x = self._takeoff_y = self._peak_y = 0.0
        # A fresh Box2D world each episode: a reused one keeps broad-phase state from earlier episodes, which
        # changes the order contacts are solved in, so the same seed would not give the same episode.
        self._destroy()
        self.world = Box2D.b2World()
        with _legs_of_length(self.leg_length):
            obs, info = super().reset(seed=seed, options=options)     # gymnasium steps once in here
        self._t = 0
        return obs, info

    # ---------------------------------------------------------------- reward

    def _feet_on_ground(self) -> bool:
        return bool(self.legs[1].ground_contact or self.legs[3].ground_contact)

    def step(self, action):
        obs, standard, terminated, _, info = super().step(action)
        pos, vel = self.hull.position, self.hull.linearVelocity
        effort = float(np.sum(np.clip(np.abs(np.asarray(action, dtype=np.float64)), 0.0, 1.0)))
        energy = self.energy_cost * bw.MOTORS_TORQUE * effort
        landing = 0.0
        on_ground = self._feet_on_ground()
        if on_ground:
            if self._flying:                               # the first contact after a flight: a landing
                if self.reward_kind == "high_jump":
                    landing = (self._peak_y - self._takeoff_y) - abs(pos.x - START_X)
                elif self.reward_kind == "long_jump":
                    landing = pos.x - self._contact_x
                info["landing"] = landing
            self._flying, self._grounded = False, True
            self._contact_x, self._takeoff_y = float(pos.x), float(pos.y)
        elif self._grounded:
            if not self._flying:
                self._flying, self._peak_y = True, float(pos.y)
            self._peak_y = max(self._peak_y, float(pos.y))
        if self.reward_kind == "standard":
            # gymnasium's shaping (130 x / 30 - 5 |hull angle|, per step) with this task's energy cost
            reward = standard + (0.00035 - self.energy_cost) * bw.MOTORS_TORQUE * effort
        elif self.reward_kind == "run":
            reward = 0.1 * float(vel.x) - energy
        else:
            reward = landing - energy
        if self.game_over or pos.x < 0:
            reward, terminated = -self.fall_penalty, True
            info["fell"] = True
        elif pos.x > self.finish_x:
            terminated = True
            info["finished"] = True
        self._t = getattr(self, "_t", 0) + 1
        return obs, float(reward), bool(terminated), self._t >= self.max_steps, info


def _stumps(first_x: float, spacing: float, width: float, height: float, end_x: float) -> list:
    """Stumps of `width` x `height` from `first_x` on, `spacing` meters of ground between them, before `end_x`."""
    out, x = [], first_x
    while spacing > 0 and x + width < end_x:
        out.append((x, width, height))
        x += width + spacing
    return out


class BipedalTrackTaskSet:
    """Track and field (paper A.3): high jump, long jump, three runs and hurdles, one body (leg length 45)."""

    kind = "bipedal_track"
    envs_per_actor = 8         # runtime.envs_per_actor's default

    def __init__(self, cfg: BipedalTrackTasks):
        self.cfg = cfg
        self.names = tuple(cfg.tasks)
        probe = self.make_env(0, "eval")
        self.observation_space, self.action_space = probe.observation_space, probe.action_space

    def spec(self, task: int) -> dict:
        """The WalkerEnv arguments of `task` (its reward, stumps and finish line)."""
        c, name = self.cfg, self.names[task]
        finish = {"high_jump": COURSE_END, "long_jump": c.long_jump_finish, "sprint": c.sprint_finish,
                  "medium_run": c.medium_run_finish, "marathon": c.marathon_finish, "hurdles": c.marathon_finish}[name]
        stumps = (_stumps(c.first_hurdle, c.hurdle_spacing, c.hurdle_width, c.hurdle_height, finish)
                  if name == "hurdles" else [])
        reward = name if name in ("high_jump", "long_jump") else "run"
        energy = c.marathon_energy_cost if name == "marathon" else c.energy_cost
        return dict(reward=reward, leg_length=c.leg_length, stumps=stumps, finish_x=finish, energy_cost=energy,
                    fall_penalty=c.fall_penalty)

    def make_env(self, task: int, mode: Mode, render_mode: str | None = None) -> WalkerEnv:
        steps = self.cfg.train_max_steps if mode == "train" else self.cfg.eval_max_steps
        return WalkerEnv(**self.spec(task), max_steps=steps, render_mode=render_mode)

    def describe(self, task: int) -> str:
        s = self.spec(task)
        what = {"high_jump": "jump up in place (paid on landing: peak height gained minus distance from the start)",
                "long_jump": f"jump far (paid on landing: distance since the last ground contact) until x > {s['finish_x']:.1f} m",
                "run": f"run (0.1 x velocity per step) until x > {s['finish_x']:.1f} m"}[s["reward"]]
        hurdles = f", {len(s['stumps'])} hurdles {self.cfg.hurdle_height:g} m tall" if s["stumps"] else ""
        return f"{what}{hurdles}; leg length {s['leg_length']:g}, energy cost {s['energy_cost']:g}"

    def true_clusters(self) -> list[int] | None:
        return None

    def optimal_return(self, task: int) -> float | None:
        return None


class BipedalLegsTaskSet:
    """Leg length x obstacles (paper A.3): for each leg length, no obstacles and obstacles at each spacing."""

    kind = "bipedal_legs"
    envs_per_actor = 8         # runtime.envs_per_actor's default

    def __init__(self, cfg: BipedalLegsTasks):
        self.cfg = cfg
        self.pairs = [(leg, gap) for leg in cfg.leg_lengths for gap in cfg.obstacle_spacings]
        self.names = tuple(f"legs{leg:g}_" + (f"every{gap:g}m" if gap > 0 else "flat") for leg, gap in self.pairs)
        if len(set(self.names)) != len(self.names):
            self.names = tuple(f"{n}_{i}" for i, n in enumerate(self.names))
        probe = self.make_env(0, "eval")
        self.observation_space, self.action_space = probe.observation_space, probe.action_space

    def spec(self, task: int) -> dict:
        c = self.cfg
        leg, gap = self.pairs[task]
        return dict(reward="standard", leg_length=leg,
                    stumps=_stumps(c.first_obstacle, gap, c.obstacle_width, c.obstacle_height, c.finish_x),
                    finish_x=c.finish_x, energy_cost=c.energy_cost, fall_penalty=c.fall_penalty)

    def make_env(self, task: int, mode: Mode, render_mode: str | None = None) -> WalkerEnv:
        steps = self.cfg.train_max_steps if mode == "train" else self.cfg.eval_max_steps
        return WalkerEnv(**self.spec(task), max_steps=steps, render_mode=render_mode)

    def describe(self, task: int) -> str:
        leg, gap = self.pairs[task]
        obstacles = (f"stumps {self.cfg.obstacle_height:g} m tall every {gap:g} m" if gap > 0 else "flat ground")
        return f"walk to x > {self.cfg.finish_x:.1f} m (gymnasium's reward) with leg length {leg:g}, {obstacles}"

    def true_clusters(self) -> list[int] | None:
        return None

    def optimal_return(self, task: int) -> float | None:
        return None
