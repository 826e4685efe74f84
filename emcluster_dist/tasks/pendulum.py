"""Pendulum lengths (paper A.2; reference code section 1.3).

Gymnasium's Pendulum (g = 10, m = 1, dt = 0.05, torque clipped to +-2,
reward -(theta^2 + 0.1 thetadot^2 + 0.001 u^2), random start), with the pole
length set per task. The length enters only the dynamics:
thetadot' = thetadot + (3 g / (2 l) sin(theta) + 3 / (m l^2) u) dt.
The pendulum never terminates; the time limit truncates (500 training steps,
200 evaluation steps, as in the reference code).
"""
from __future__ import annotations

from gymnasium.envs.classic_control.pendulum import PendulumEnv

from emcluster_dist.config import PendulumTasks
from emcluster_dist.tasks.base import Mode


class LengthPendulumEnv(PendulumEnv):
    """Pendulum with pole length `length` and a built-in time limit of `max_steps`."""

    def __init__(self, length: float, gravity: float, max_steps: int):
        super().__init__(g=gravity)
        self.l = length
        self.max_steps = max_steps
        self._t = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._t = 0
        return super().reset(seed=seed, options=options)

    def step(self, action):
        obs, reward, terminated, _, info = super().step(action)
        self._t += 1
        return obs, float(reward), terminated, self._t >= self.max_steps, info


class PendulumTaskSet:
    """One task per pole length, in the configured order."""

    kind = "pendulum"

    def __init__(self, cfg: PendulumTasks):
        self.cfg = cfg
        self.names = tuple(f"length_{length:g}" for length in cfg.lengths)
        if len(set(self.names)) != len(self.names):
            self.names = tuple(f"{n}_{i}" for i, n in enumerate(self.names))
        probe = self.make_env(0, "eval")
        self.observation_space, self.action_space = probe.observation_space, probe.action_space

    def make_env(self, task: int, mode: Mode) -> LengthPendulumEnv:
        c = self.cfg
        return LengthPendulumEnv(c.lengths[task], c.gravity,
                                 c.train_max_steps if mode == "train" else c.eval_max_steps)

    def describe(self, task: int) -> str:
        return f"swing up and balance a pole of length {self.cfg.lengths[task]:g} (g = {self.cfg.gravity:g})"

    def true_clusters(self) -> list[int] | None:
        """No grouping was built in: which lengths transfer is what EM finds out."""
        return None

    def optimal_return(self, task: int) -> float | None:
        """Not known in closed form for the swing-up."""
        return None
