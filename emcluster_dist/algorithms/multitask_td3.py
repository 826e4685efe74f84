"""The multi-task TD3 baselines: one network for all tasks, with per-task layers.

- Multi-head TD3 (paper A.2, after D'Eramo et al. 2020): a per-task input
  layer and a per-task output layer around shared hidden layers, in the actor
  and in each critic.
- PCGrad TD3 (Yu et al. 2020, "Gradient Surgery"): shared hidden layers and
  a per-task output layer; each update takes the gradient of every task's
  loss separately and, where two tasks' gradients on the shared layers
  conflict (negative dot product), projects one onto the normal plane of the
  other before summing.

Both keep one replay ring per task and learn from `batch_size` transitions of
every task that has data in each update (the replay lays a batch out task by
task), so each task's loss is a mean over its own rows and the tasks weigh
the same. The task id picks the per-task layers when acting.

Sizes: paper A.2 widens the multi-head net's first hidden layer so that its
parameter count is at least EM's n policies; `match_policies` does this for
any task count (for the paper's 7 pendulum lengths and 4 policies of (64, 64)
that gives a first layer of 182, where the paper's table names 96: its 96 was
sized for another task count). Differences from the reference code, on
purpose: ReLU in every hidden layer (its multi-head critic's shared layer was
a sigmoid; paper A.2 says ReLU), and the paper's Table 1 settings instead of
its lr 1e-3, batch 1000, update rate 5. PCGrad is not in the reference code;
it is written from Yu et al. 2020 and projects the shared layers' gradients
only (per-task layers get gradient from their own task alone, so they cannot
conflict).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from gymnasium import spaces
from torch import nn
from torch.nn import functional as F

from emcluster_dist.algorithms.td3 import TD3, TD3Config
from emcluster_dist.config.fields import ConfigError, bounded
from emcluster_dist.types import TransitionBatch


@dataclass
class MultiTaskTD3Config(TD3Config):
    """The multi-task TD3 baselines' extra settings: how the one network is sized against EM's n policies."""

    match_policies: int = bounded(4, ge=0)
    """Widen the first hidden layer until the network has at least as many parameters as this many single-task TD3 agents of match_hidden (paper A.2); 0 keeps hidden as given."""
    match_hidden: list[int] = bounded([64, 64], ge=1)
    """Hidden widths of the single-task TD3 agents to match."""


@dataclass
class MultiHeadTD3Config(MultiTaskTD3Config):
    """Multi-head TD3 (paper A.2): per-task input and output layers around shared hidden layers, a replay ring of buffer_capacity per task."""

    kind: Literal["multihead_td3"] = "multihead_td3"
    hidden: list[int] = bounded([96, 64], ge=1)
    """Hidden widths; the first layer is per task, the rest shared (at least two layers)."""

    def check(self) -> None:
        if len(self.hidden) < 2:
            raise ConfigError(f"algorithm.hidden: multihead_td3 needs at least two hidden layers (a per-task one "
                              f"and a shared one), got {self.hidden}")


@dataclass
class PCGradTD3Config(MultiTaskTD3Config):
    """PCGrad TD3 (Yu et al. 2020): shared hidden layers, per-task output layers, conflicting task gradients projected."""

    kind: Literal["pcgrad_td3"] = "pcgrad_td3"
    hidden: list[int] = bounded([128, 128], ge=1)
    """Hidden widths, all shared (paper A.2: 128, 128 for pendulum)."""

    def check(self) -> None:
        if not self.hidden:
            raise ConfigError("algorithm.hidden: pcgrad_td3 needs at least one shared hidden layer")


class TaskNet(nn.Module):
    """Linear layers with ReLU between them; the layers in `task_layers` have one copy per task.

    Input is laid out by task group, [groups, rows, features], and `groups`
    holds each group's task id; a per-task layer applies that task's weights
    to its group (one batched matmul). Initialised like nn.Linear.
    """

    def __init__(self, inputs: int, hidden: list[int], outputs: int, n_tasks: int, task_layers: set[int]):
        super().__init__()
        self.tap = False          # record each shared layer's input and output (for per-task gradients)
        self.taps: list[tuple[torch.Tensor, torch.Tensor]] = []
        sizes = [inputs, *hidden, outputs]
        self.per_task = [i in task_layers for i in range(len(sizes) - 1)]
        self.weights, self.biases = nn.ParameterList(), nn.ParameterList()
        for (a, b), per_task in zip(zip(sizes, sizes[1:]), self.per_task):
            bound = 1.0 / math.sqrt(a)
            w_shape, b_shape = ((n_tasks, a, b), (n_tasks, b)) if per_task else ((b, a), (b,))
            self.weights.append(nn.Parameter(torch.empty(w_shape).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(b_shape).uniform_(-bound, bound)))

    def forward(self, x: torch.Tensor, groups: torch.Tensor) -> torch.Tensor:
        last = len(self.per_task) - 1
        tap = self.tap and torch.is_grad_enabled()
        if tap:
            self.taps = []
        for i, (w, b, per_task) in enumerate(zip(self.weights, self.biases, self.per_task)):
            if per_task:
                x = torch.baddbmm(b[groups].unsqueeze(1), x, w[groups])
            else:
                z = F.linear(x, w, b)
                if tap:
                    self.taps.append((x, z))
                x = z
            if i < last:
                x = torch.relu(x)
        return x

    def shared_parameters(self) -> list[nn.Parameter]:
        return [p for w, b, per_task in zip(self.weights, self.biases, self.per_task) if not per_task
                for p in (w, b)]

    def task_parameters(self) -> list[nn.Parameter]:
        return [p for w, b, per_task in zip(self.weights, self.biases, self.per_task) if per_task
                for p in (w, b)]


def task_net_parameters(inputs: int, hidden: list[int], outputs: int, n_tasks: int, task_layers: set[int]) -> int:
    sizes = [inputs, *hidden, outputs]
    return sum((a * b + b) * (n_tasks if i in task_layers else 1) for i, (a, b) in enumerate(zip(sizes, sizes[1:])))


def td3_parameters(obs_dim: int, act_dim: int, hidden: list[int], n_tasks: int = 1,
                   task_layers: set[int] = frozenset()) -> int:
    """Parameters of one TD3 agent: its actor and twin critics (targets not counted)."""
    return (task_net_parameters(obs_dim, hidden, act_dim, n_tasks, task_layers)
            + 2 * task_net_parameters(obs_dim + act_dim, hidden, 1, n_tasks, task_layers))


def matched_hidden(obs_dim: int, act_dim: int, n_tasks: int, task_layers: set[int], hidden: list[int],
                   match_policies: int, match_hidden: list[int]) -> list[int]:
    """`hidden` with its first layer widened, if need be, until the agent has at least as many
    parameters as `match_policies` single-task TD3 agents of `match_hidden` (paper A.2)."""
    if match_policies == 0:
        return list(hidden)
    target = match_policies * td3_parameters(obs_dim, act_dim, match_hidden)
    widths = list(hidden)
    count = lambda w: td3_parameters(obs_dim, act_dim, [w, *widths[1:]], n_tasks, task_layers)  # noqa: E731
    slope = count(widths[0] + 1) - count(widths[0])                  # linear in the first width
    if count(widths[0]) < target:
        widths[0] += math.ceil((target - count(widths[0])) / slope)
    return widths


def pcgrad(grads: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    """Yu et al. 2020, Algorithm 1: `grads` is [tasks, parameters]; returns the summed update.

    Each task's gradient is projected, in a random order of the other tasks, onto
    the normal plane of every other task's (original) gradient it conflicts with.
    Every projected gradient stays a combination of the original ones, so the
    projections run on the tasks x tasks Gram matrix (coefficients, no long
    vectors) and one product at the end forms the sum.
    """
    n = len(grads)
    gram = (grads @ grads.T).double().cpu().numpy()
    coef = np.eye(n)                      # projected gradient i = sum_k coef[i, k] * grads[k]
    for i in range(n):
        for j in rng.permutation(n):
            if j == i or gram[j, j] == 0.0:
                continue
            dot = coef[i] @ gram[:, j]
            if dot < 0.0:
                coef[i, j] -= dot / gram[j, j]
    return torch.as_tensor(coef.sum(0), dtype=grads.dtype, device=grads.device) @ grads


def task_gradients(nets: list[TaskNet], losses: torch.Tensor) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
    """Per-task gradients of the shared layers of `nets`, [tasks, parameters] in `shared_parameters()`
    order, and the summed gradients of their per-task layers, from one backward pass of `losses`
    (one per task group, computed by the last forward pass of `nets` with `tap` on)."""
    taps = [t for net in nets for t in net.taps]
    own = [p for net in nets for p in net.task_parameters()]
    grads = torch.autograd.grad(losses.sum(), [z for _, z in taps] + own)
    per_task = []
    for (x, _), delta in zip(taps, grads[:len(taps)]):
        per_task += [torch.einsum("gbo,gbi->goi", delta, x.detach()).flatten(1), delta.sum(1)]
    return torch.cat(per_task, 1), grads[len(taps):]


class MultiTaskTD3(TD3):
    """TD3 on one task-conditioned network; subclasses say which layers are per task."""

    replay_kind = "ring_per_task"

    def __init__(self, cfg: MultiTaskTD3Config, observation_space: spaces.Space, action_space: spaces.Space,
                 n_tasks: int, seed: int = 0, device: str = "cpu"):
        obs_dim, act_dim = int(np.prod(observation_space.shape)), int(np.prod(action_space.shape))
        self.task_layers = self._task_layers(len(cfg.hidden))
        self.hidden = matched_hidden(obs_dim, act_dim, n_tasks, self.task_layers, cfg.hidden,
                                     cfg.match_policies, cfg.match_hidden)
        super().__init__(cfg, observation_space, action_space, n_tasks, seed, device)

    @staticmethod
    def _task_layers(n_hidden: int) -> set[int]:
        """Indices of the per-task layers among the n_hidden + 1 layers."""
        raise NotImplementedError  # abstract

    def _make_net(self, inputs: int, outputs: int) -> nn.Module:
        return TaskNet(inputs, self.hidden, outputs, self.n_tasks, self.task_layers)

    def _actor_rows(self, x: torch.Tensor, tasks: np.ndarray) -> torch.Tensor:
        """Rows of one task go through that task's layers together: one forward pass per task present."""
        out = torch.empty(len(x), int(np.prod(self.act_shape)), device=self.device)
        for task in np.unique(tasks):
            rows = torch.as_tensor(np.flatnonzero(tasks == task), device=self.device)
            out[rows] = self.actor(x[rows].unsqueeze(0), torch.tensor([int(task)], device=self.device))[0].float()
        return out

    def _groups(self, batch: TransitionBatch) -> torch.Tensor:
        b = self.cfg.batch_size
        if len(batch) % b:
            raise ValueError(f"a multi-task batch holds batch_size={b} rows per task, got {len(batch)} rows")
        return torch.as_tensor(batch.task[::b].astype(np.int64), device=self.device)

    def _layout(self, x: np.ndarray, groups: torch.Tensor) -> torch.Tensor:
        return torch.tensor(x, dtype=torch.float32, device=self.device).reshape(len(groups), len(x) // len(groups), -1)

    def _group_means(self, x: torch.Tensor) -> torch.Tensor:
        return x.mean(dim=(1, 2))


class MultiHeadTD3(MultiTaskTD3):
    """Per-task input and output layers, shared hidden layers; the per-task losses are summed."""

    @staticmethod
    def _task_layers(n_hidden: int) -> set[int]:
        return {0, n_hidden}


class PCGradTD3(MultiTaskTD3):
    """Shared hidden layers, per-task output layers, conflicting gradients projected (PCGrad).

    Per-task gradients of the shared layers come from one backward pass: a
    task's loss depends only on its own rows (the layers act row by row and
    the heads are per task), so for a shared linear layer z = x W^T + b the
    gradient of task g's loss is the sum over g's rows of dL/dz x^T. The
    layers record x and z in the forward pass; one backward gives dL/dz.
    (Seven separate backward passes, one per task, cost about four times as much.)
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        for net in (self.actor, self.critic1, self.critic2):
            net.tap = True

    @staticmethod
    def _task_layers(n_hidden: int) -> set[int]:
        return {n_hidden}

    def _step(self, opt: torch.optim.Optimizer, losses: torch.Tensor, rng: np.random.Generator) -> None:
        nets = [self.actor] if opt is self.actor_opt else [self.critic1, self.critic2]
        shared = [p for net in nets for p in net.shared_parameters()]
        own = [p for net in nets for p in net.task_parameters()]
        per_task, own_grads = task_gradients(nets, losses)
        update = pcgrad(per_task, rng)
        offset = 0
        for p in shared:
            p.grad = update[offset:offset + p.numel()].view_as(p).clone()
            offset += p.numel()
        for p, g in zip(own, own_grads):     # a task's own layer gets gradient from that task only: no conflict
            p.grad = g
        opt.step()
