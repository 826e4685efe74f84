"""TD3 (Fujimoto et al. 2018) in torch: twin critics, delayed actor and target updates,
target policy smoothing, Gaussian exploration noise.

Pure math: the learner feeds it transitions and replay batches; nothing here
logs, saves or talks to Ray. Actions are handled in a normalised space
[-1, 1]: the actor's tanh output is scaled to the environment's bounds when
acting (paper A.2, "scaled to the torque limits"; the reference code forgot
this, so its pendulum torque was limited to +-1 of +-2), and replay stores
environment actions, normalised again for the critics. Noise comes from the
caller's numpy generator, so a policy's training is fixed by its derived
stream. Truncation bootstraps; only termination cuts the target.

Differences from the reference code, on purpose: no per-tensor gradient
clipping and no 1e-3 action penalty in the actor loss (neither is in the
paper), and the exploration noise is added once.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from gymnasium import spaces
from torch import nn
from torch.nn import functional as F

from emcluster_dist.algorithms.base import IncompatibleTasks
from emcluster_dist.algorithms.torch_state import (
    acting_precision,
    acting_record,
    counters,
    load_counters,
    load_acting_record,
    load_module,
    load_optimizer,
    module_arrays,
    optimizer_arrays,
    torch_device,
)
from emcluster_dist.config.fields import bounded
from emcluster_dist.types import PolicyState, TransitionBatch


@dataclass
class TD3Config:
    """TD3 (Fujimoto et al. 2018); defaults are the pendulum settings of paper Table 1."""

    kind: Literal["td3"] = "td3"
    hidden: list[int] = bounded([64, 64], ge=1)
    """Hidden layer widths of the actor and of each critic (ReLU)."""
    lr: float = bounded(3e-3, gt=0.0)
    """Adam learning rate of actor and critics."""
    batch_size: int = bounded(128, ge=1)
    """Transitions per gradient update."""
    update_rate: float = bounded(1.0, gt=0.0)
    """Gradient updates per environment step (paper Table 1: 1; the reference code used 1/5)."""
    policy_delay: int = bounded(3, ge=1)
    """Critic updates per actor and target update."""
    exploration_noise: float = bounded(0.05, ge=0.0)
    """Std of the Gaussian noise added to the actor's action while training, in units of half the action range."""
    target_noise: float = bounded(0.1, ge=0.0)
    """Std of the target policy smoothing noise, in the same units."""
    noise_clip: float = bounded(0.5, ge=0.0)
    """Both noises are clipped to +-noise_clip."""
    gamma: float = bounded(0.99, ge=0.0, le=1.0)
    """Discount factor."""
    tau: float = bounded(0.005, gt=0.0, le=1.0)
    """Polyak rate of the target networks."""
    warmup_steps: int = bounded(10_000, ge=0)
    """Environment steps (per policy) before the first update."""
    random_warmup: bool = True
    """Act uniformly at random during the warm-up (the reference code used the untrained actor)."""
    buffer_capacity: int = bounded(2_000_000, ge=1)
    """Replay capacity in transitions, per policy."""
    torch_threads: int = bounded(1, ge=1)
    """torch threads per learner or evaluator process (small nets are fastest on one)."""


class MLP(nn.Module):
    """Linear layers with ReLU between them (nn.Linear's initialisation).

    The forward pass calls F.linear on the layers' own parameters instead of
    going through every submodule's __call__: for 64-unit nets the module
    machinery costs about a tenth of a TD3 update. `groups` is the task-net
    interface (algorithms/multitask_td3.py); one net for all tasks ignores it.
    """

    def __init__(self, inputs: int, hidden: list[int], outputs: int):
        super().__init__()
        sizes = [inputs, *hidden, outputs]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes, sizes[1:]))
        self._params = [(layer.weight, layer.bias) for layer in self.layers]

    def forward(self, x: torch.Tensor, groups: torch.Tensor | None = None) -> torch.Tensor:
        last = len(self._params) - 1
        for i, (w, b) in enumerate(self._params):
            x = F.linear(x, w, b)
            if i < last:
                x = torch.relu(x)
        return x


def parameter_count(*modules: nn.Module) -> int:
    """Trainable parameters of `modules` (TD3's size: actor and both critics, no targets)."""
    return sum(p.numel() for m in modules for p in m.parameters())


class TD3:
    """One deterministic actor, twin critics, and their targets.

    The update is written for task groups so that the multi-task variants
    (algorithms/multitask_td3.py) only change the networks, the batch layout
    and how per-task losses become a gradient: here a batch is one group, the
    nets ignore the task, and the loss is plain.
    """

    uses_replay = True
    replay_kind = "ring"

    @property
    def batch_size(self) -> int:
        return self.cfg.batch_size

    def __init__(self, cfg: TD3Config, observation_space: spaces.Space, action_space: spaces.Space,
                 n_tasks: int, seed: int = 0, device: str = "cpu"):
        if not isinstance(observation_space, spaces.Box) or not isinstance(action_space, spaces.Box):
            raise IncompatibleTasks("td3 needs continuous (Box) observations and actions, "
                                    f"got {type(observation_space).__name__} / {type(action_space).__name__}")
        torch.set_num_threads(cfg.torch_threads)
        self.cfg = cfg
        self.device = torch_device(device)
        self.obs_shape = observation_space.shape
        self.act_shape = action_space.shape
        self.low = action_space.low.astype(np.float32)
        self.high = action_space.high.astype(np.float32)
        self.n_tasks = n_tasks
        if not hasattr(self, "hidden"):       # the multi-task variants size theirs first
            self.hidden = list(cfg.hidden)
        obs_dim, act_dim = int(np.prod(self.obs_shape)), int(np.prod(self.act_shape))
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.actor = self._make_net(obs_dim, act_dim)
            self.critic1 = self._make_net(obs_dim + act_dim, 1)
            self.critic2 = self._make_net(obs_dim + act_dim, 1)
        self.actor_target = self._make_net(obs_dim, act_dim)
        self.critic1_target = self._make_net(obs_dim + act_dim, 1)
        self.critic2_target = self._make_net(obs_dim + act_dim, 1)
        for target, online in self._pairs():
            target.load_state_dict(online.state_dict())
            target.requires_grad_(False)
        for net in self._named_nets().values():
            net.to(self.device)
        self.inference_dtype = "float32"     # runtime.inference_dtype, set by make_algorithm (acting only)
        self.env_steps = 0       # environment steps this policy has trained on
        # the env_steps count its current warm-up began at: 0, or where an empty replay made it warm up
        # again (warm_again: a resume or a replaced replay with replay.persist off)
        self.warm_from = 0
        self.updates = 0         # critic updates
        self._credit = 0.0       # fractional updates owed (update_rate < 1)

    # The optimizers are made on first use, in the learner: an evaluator or collector only acts, and
    # making torch's first optimizer in a process imports torch._dynamo (about 1.3 s of CPU per
    # actor start on these machines, paid again on every replacement).
    @functools.cached_property
    def actor_opt(self) -> torch.optim.Optimizer:
        return torch.optim.Adam(self.actor.parameters(), lr=self.cfg.lr, fused=True)

    @functools.cached_property
    def critic_opt(self) -> torch.optim.Optimizer:
        return torch.optim.Adam([*self.critic1.parameters(), *self.critic2.parameters()], lr=self.cfg.lr, fused=True)

    def make_optimizers(self) -> None:
        """Make the optimizers now (a learner, as it starts: within the actor start's deadline, not
        inside its first call's)."""
        self.actor_opt, self.critic_opt

    @property
    def size(self) -> str:
        """Network widths and trainable parameters, for the run's start-up line."""
        return f"hidden {self.hidden}, {parameter_count(self.actor, self.critic1, self.critic2):,} parameters"

    def _named_nets(self) -> dict[str, nn.Module]:
        return {"actor": self.actor, "critic1": self.critic1, "critic2": self.critic2,
                "actor_target": self.actor_target, "critic1_target": self.critic1_target,
                "critic2_target": self.critic2_target}

    def _pairs(self):
        return ((self.actor_target, self.actor), (self.critic1_target, self.critic1),
                (self.critic2_target, self.critic2))

    # ---------------------------------------------------------------- what the multi-task variants change

    def _make_net(self, inputs: int, outputs: int) -> nn.Module:
        return MLP(inputs, self.hidden, outputs)

    def _actor_rows(self, x: torch.Tensor, tasks: np.ndarray) -> torch.Tensor:
        """The actor's pre-tanh output for rows `x` [B, obs], row i on task `tasks[i]`: one net ignores the task."""
        return self.actor(x)

    def _layout(self, x: np.ndarray, groups: torch.Tensor | None) -> torch.Tensor:
        """A batch field as a float tensor on the device, one row per transition (a copy: batches
        from a replay actor arrive as read-only views of Ray's object store)."""
        return torch.tensor(x, dtype=torch.float32, device=self.device).reshape(len(x), -1)

    def _groups(self, batch: TransitionBatch) -> torch.Tensor | None:
        return None

    def _group_means(self, x: torch.Tensor) -> torch.Tensor:
        """Per-group means of a per-row quantity: here one group."""
        return x.mean().reshape(1)

    def _step(self, opt: torch.optim.Optimizer, losses: torch.Tensor, rng: np.random.Generator) -> None:
        """One optimizer step on the per-group losses (summed)."""
        opt.zero_grad(set_to_none=True)
        losses.sum().backward()
        opt.step()

    # ---------------------------------------------------------------- acting

    def _to_env(self, a: np.ndarray) -> np.ndarray:
        return self.low + (a + 1.0) * 0.5 * (self.high - self.low)

    def _to_unit(self, a: np.ndarray | torch.Tensor):
        return (a - self.low) / (self.high - self.low) * 2.0 - 1.0

    def act(self, obs: np.ndarray, task: int, explore: bool, rng: np.random.Generator) -> np.ndarray:
        return self.act_batch(np.asarray(obs)[None], np.array([task]), explore, rng)[0]

    def act_batch(self, obs: np.ndarray, tasks: np.ndarray, explore: bool, rng: np.random.Generator) -> np.ndarray:
        """Actions for the rows of `obs` (row i on task `tasks[i]`), one actor forward pass for all;
        with `explore`, each row's own clipped Gaussian noise (uniform actions during the random warm-up)."""
        c = self.cfg
        shape = (len(obs), *self.act_shape)
        if explore and c.random_warmup and self.env_steps - self.warm_from < c.warmup_steps:
            return self._to_env(rng.uniform(-1.0, 1.0, shape).astype(np.float32))
        with torch.no_grad(), acting_precision(self.device, self.inference_dtype):
            a = torch.tanh(self._actor_rows(torch.as_tensor(np.asarray(obs), dtype=torch.float32,
                                                            device=self.device).reshape(len(obs), -1),
                                            np.asarray(tasks)))
        a = a.float().cpu().numpy().reshape(shape)
        if explore:
            noise = np.clip(rng.normal(0.0, c.exploration_noise, shape), -c.noise_clip, c.noise_clip)
            a = np.clip(a + noise, -1.0, 1.0)
        return self._to_env(a.astype(np.float32))

    # ---------------------------------------------------------------- learning

    def on_env_step(self) -> int:
        """Count one environment step; return how many gradient updates are due now."""
        self.env_steps += 1
        if self.env_steps - self.warm_from <= self.cfg.warmup_steps:
            return 0
        self._credit += self.cfg.update_rate
        due = int(self._credit)
        self._credit -= due
        return due

    def warm_again(self) -> int:
        """Warm up again from here, as a fresh policy does (random actions where random_warmup, no updates
        for warmup_steps): its replay is empty though it has trained. Returns the steps of the warm-up."""
        self.warm_from = self.env_steps
        return self.cfg.warmup_steps

    def learn(self, batch: TransitionBatch, rng: np.random.Generator) -> dict[str, float]:
        """One critic update, and every `policy_delay`-th one an actor and target update."""
        c = self.cfg
        groups = self._groups(batch)
        obs, next_obs = self._layout(batch.obs, groups), self._layout(batch.next_obs, groups)
        act = self._layout(self._to_unit(batch.action), groups)
        reward, keep = self._layout(batch.reward, groups), 1.0 - self._layout(batch.terminated, groups)
        noise = torch.from_numpy(np.clip(rng.normal(0.0, c.target_noise, tuple(act.shape)), -c.noise_clip,
                                         c.noise_clip).astype(np.float32)).to(self.device)
        with torch.no_grad():
            next_act = (torch.tanh(self.actor_target(next_obs, groups)) + noise).clamp(-1.0, 1.0)
            sa2 = torch.cat([next_obs, next_act], -1)
            target = reward + c.gamma * keep * torch.min(self.critic1_target(sa2, groups),
                                                         self.critic2_target(sa2, groups))
        sa = torch.cat([obs, act], -1)
        q1, q2 = self.critic1(sa, groups), self.critic2(sa, groups)
        critic_losses = self._group_means((q1 - target) ** 2) + self._group_means((q2 - target) ** 2)
        if not bool(torch.isfinite(critic_losses).all()):
            # Dropped, not applied: one NaN step would poison every weight. The learner stops or counts it.
            return {"nonfinite_loss": 1.0}
        self._step(self.critic_opt, critic_losses, rng)
        self.updates += 1
        metrics = {"critic_loss": critic_losses.mean().item(), "q": q1.detach().mean().item()}
        if self.updates % c.policy_delay == 0:
            actor_losses = -self._group_means(self.critic1(torch.cat([obs, torch.tanh(self.actor(obs, groups))], -1),
                                                           groups))
            if not bool(torch.isfinite(actor_losses).all()):
                return {**metrics, "nonfinite_loss": 1.0}
            self._step(self.actor_opt, actor_losses, rng)
            with torch.no_grad():
                for target, online in self._pairs():
                    torch._foreach_lerp_(list(target.parameters()), list(online.parameters()), c.tau)
            metrics["actor_loss"] = actor_losses.mean().item()
        return metrics

    # ---------------------------------------------------------------- state

    def get_state(self) -> PolicyState:
        arrays: dict[str, np.ndarray] = {}
        for name, module in self._named_nets().items():
            arrays.update(module_arrays(name, module))
        arrays.update(optimizer_arrays("actor_opt", self.actor_opt))
        arrays.update(optimizer_arrays("critic_opt", self.critic_opt))
        arrays["credit"] = np.array(self._credit)
        return PolicyState(arrays, counters(self))

    def acting_state(self) -> PolicyState:
        """What acting needs (the actor and the counters): the weights a collector pulls."""
        return acting_record("actor", self.actor, self)

    def load_acting_state(self, state: PolicyState) -> None:
        load_acting_record("actor", self.actor, self, state)

    def set_state(self, state: PolicyState) -> None:
        a = state.arrays
        for name, module in self._named_nets().items():
            load_module(name, module, a)
        load_optimizer("actor_opt", self.actor_opt, a)
        load_optimizer("critic_opt", self.critic_opt, a)
        self._credit = float(a.get("credit", 0.0))
        load_counters(self, state.counters)
