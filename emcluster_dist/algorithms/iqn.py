"""IQN (Dabney et al. 2018) in torch: a Nature-DQN torso, a cosine quantile embedding, one output
head per game on the shared body (paper A.4), Dopamine's defaults.

Pure math, like TD3: the learner feeds it steps and replay batches (frame
stacks rebuilt by frame_replay.FrameRing, n-step returns summed there). A
game's head has that game's minimal action count, so a policy only ever
chooses valid actions. Exploration is epsilon-greedy from the caller's numpy
generator; quantile fractions are drawn from it too, so a run is fixed by
its seeds.

Differences from the reference code, on purpose (docs/deviations.md): its
IQN ran the Python defaults of its Dopamine copy (N = N' = 32, n-step 1,
lr 2.5e-4) because no gin file was parsed, while the paper claims Dopamine's
defaults; these are Dopamine's IQN defaults (N = N' = 64, K = 32, n-step 3,
lr 5e-5). The torso uses unpadded convolutions (7 x 7 x 64 = 3136 features,
the Nature network), where Dopamine's TF code pads ("SAME", 11 x 11 x 64).
Updates start after `min_replay` steps of the policy (the reference code
counted the sampled game's buffer). Against Dopamine itself: the target copy
of a step that also updates happens before that update (Dopamine copies after
it), and layers keep torch's default initialisation (Dopamine: variance
scaling, 1/sqrt(3), uniform, fan in).
"""
from __future__ import annotations

import copy
import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from gymnasium import spaces
from torch import nn
from torch.nn import functional as F

from emcluster_dist.algorithms.base import IncompatibleTasks
from emcluster_dist.algorithms.torch_state import (
    INFERENCE_DTYPES,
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
from emcluster_dist.config.fields import ConfigError, bounded
from emcluster_dist.frame_replay import StackedBatch
from emcluster_dist.types import PolicyState


@dataclass
class IQNConfig:
    """IQN (Dabney et al. 2018) with a Nature-DQN torso and one output head per game (paper A.4); Dopamine's defaults."""

    kind: Literal["iqn"] = "iqn"
    num_tau_samples: int = bounded(64, ge=1)
    """N: quantile samples of the online network per update."""
    num_tau_prime_samples: int = bounded(64, ge=1)
    """N': quantile samples of the target network per update."""
    num_quantile_samples: int = bounded(32, ge=1)
    """K: quantile samples for choosing actions (mean over them)."""
    quantile_embedding_dim: int = bounded(64, ge=1)
    """Cosine features of a quantile fraction."""
    kappa: float = bounded(1.0, gt=0.0)
    """Huber threshold of the quantile loss."""
    n_step: int = bounded(3, ge=1)
    """Steps summed in the return target."""
    gamma: float = bounded(0.99, ge=0.0, le=1.0)
    """Discount factor."""
    lr: float = bounded(5e-5, gt=0.0)
    """Adam learning rate."""
    adam_eps: float = bounded(3.125e-4, gt=0.0)
    """Adam epsilon."""
    batch_size: int = bounded(32, ge=1)
    """Transitions per update, from one game's buffer."""
    update_period: int = bounded(4, ge=1)
    """Environment steps per update."""
    target_update_period: int = bounded(8000, ge=1)
    """Environment steps between target network copies."""
    min_replay: int = bounded(20_000, ge=1)
    """Environment steps (per policy) before the first update."""
    epsilon_start: float = bounded(1.0, ge=0.0, le=1.0)
    """Training epsilon at the start (epsilon-greedy)."""
    epsilon_end: float = bounded(0.01, ge=0.0, le=1.0)
    """Training epsilon after the decay."""
    epsilon_decay_steps: int = bounded(250_000, ge=1)
    """Environment steps (after min_replay) over which epsilon falls linearly."""
    epsilon_eval: float = bounded(0.001, ge=0.0, le=1.0)
    """Epsilon of evaluation (E-step) episodes."""
    reward_clip: float | None = bounded(1.0, gt=0.0)
    """Training rewards are clipped to +-this (null: raw); reported returns are always raw."""
    buffer_capacity: int = bounded(300_000, ge=2)
    """Replay capacity in transitions per (policy, game) (paper A.4: 3e5)."""
    width: float = bounded(1.0, gt=0.0)
    """Scales every channel count and hidden width (to match parameter counts across strategies)."""
    torch_threads: int = bounded(1, ge=1)
    """torch threads per learner or evaluator process."""
    torso: Literal["nature", "minatar"] = "nature"
    """The network before the quantile embedding: nature, the Nature DQN convolutions on 84x84 frame stacks (512 hidden); minatar, the MinAtar paper's one 16-channel 3x3 convolution on a 10x10 MinAtar state (128 hidden; tasks.kind minatar)."""

    def check(self) -> None:
        if self.epsilon_end > self.epsilon_start:
            raise ConfigError(f"algorithm.epsilon_end: {self.epsilon_end} is above epsilon_start {self.epsilon_start}")


def _scaled(n: int, width: float) -> int:
    return max(1, int(round(n * width)))


class IQNNetwork(nn.Module):
    """Torso -> features * cosine embedding of tau -> hidden -> the game's head.

    torso "nature": the Nature DQN convolutions (32 8x8/4, 64 4x4/2, 64 3x3/1) on [stack, size, size]
    frame stacks, 512 hidden; "minatar": the MinAtar paper's DQN, one 16-channel 3x3 convolution
    (stride 1) on a MinAtar state laid out as one [1, channels * n, n] frame, 128 hidden.
    """

    def __init__(self, obs_shape: tuple[int, ...], action_counts: tuple[int, ...], embed: int, width: float = 1.0,
                 torso: str = "nature"):
        super().__init__()
        stack, height, size = obs_shape
        if torso == "minatar":
            channels = height // size
            c1, hidden = (_scaled(n, width) for n in (16, 128))
            self.torso = nn.Sequential(nn.Unflatten(2, (channels, size)), nn.Flatten(1, 2),
                                       nn.Conv2d(channels, c1, 3, 1), nn.ReLU(), nn.Flatten())
        else:
            c1, c2, c3, hidden = (_scaled(n, width) for n in (32, 64, 64, 512))
            self.torso = nn.Sequential(nn.Conv2d(stack, c1, 8, 4), nn.ReLU(), nn.Conv2d(c1, c2, 4, 2), nn.ReLU(),
                                       nn.Conv2d(c2, c3, 3, 1), nn.ReLU(), nn.Flatten())
        with torch.no_grad():
            features = self.torso(torch.zeros(1, stack, height, size)).shape[1]
        self.embed = embed
        self.phi = nn.Linear(embed, features)
        self.fc = nn.Linear(features, hidden)
        self.heads = nn.ModuleList(nn.Linear(hidden, n) for n in action_counts)
        # cos(pi * i * tau) for i = 1..embed, as Dopamine (tf.range(1, embed + 1)); i = 0 would be a constant feature
        self.register_buffer("freqs", torch.arange(1, embed + 1, dtype=torch.float32) * math.pi, persistent=False)

    def body(self, obs: torch.Tensor, taus: torch.Tensor) -> torch.Tensor:
        """The shared body's output [batch, taus, hidden] for uint8 frame stacks `obs` at fractions `taus` [batch, n],
        computed in the weights' dtype (float32; an acting copy's bfloat16 or float16). The cosine embedding's
        arguments reach 64 pi, so they stay float32 (`freqs` is a float32 buffer in every copy)."""
        dtype = self.fc.weight.dtype
        x = self.torso(obs.to(dtype) / 255.0)                                                  # [B, D]
        phi = F.relu(self.phi(torch.cos(taus.unsqueeze(-1) * self.freqs.float()).to(dtype)))   # [B, n, D]
        return F.relu(self.fc(x.unsqueeze(1) * phi))                                           # [B, n, hidden]

    def acting_copy(self, dtype: torch.dtype) -> "IQNNetwork":
        """A copy of this network's body in `dtype` for acting (runtime.inference_dtype), `freqs` kept
        float32; no heads (acting runs the float32 ones); `refresh` copies later weights in."""
        heads, self.heads = self.heads, nn.ModuleList()
        try:
            twin = copy.deepcopy(self).to(dtype).requires_grad_(False)
        finally:
            self.heads = heads
        twin.freqs = self.freqs.clone()
        return twin

    @torch.no_grad()
    def refresh(self, source: "IQNNetwork") -> None:
        theirs = dict(source.named_parameters())
        for name, mine in self.named_parameters():
            mine.copy_(theirs[name])

    def forward(self, obs: torch.Tensor, taus: torch.Tensor, task: int) -> torch.Tensor:
        """Quantile values [batch, taus, actions of `task`] of uint8 frame stacks `obs` at fractions `taus` [batch, n]."""
        return self.heads[task](self.body(obs, taus))


def quantile_huber_loss(z: torch.Tensor, target: torch.Tensor, taus: torch.Tensor, kappa: float) -> torch.Tensor:
    """IQN's loss per sample: sum over the N online quantiles of the mean over the N' targets of
    |tau_i - 1{delta_ij < 0}| * Huber_kappa(delta_ij) / kappa, delta_ij = target_j - z_i.
    `z` [B, N], `target` [B, N'], `taus` [B, N]; returns [B]."""
    delta = target.unsqueeze(1) - z.unsqueeze(2)                              # [B, N, N']
    abs_delta = delta.abs()
    huber = torch.where(abs_delta <= kappa, 0.5 * delta ** 2, kappa * (abs_delta - 0.5 * kappa))
    weight = (taus.unsqueeze(2) - (delta.detach() < 0).float()).abs()
    return (weight * huber / kappa).mean(2).sum(1)


class IQN:
    uses_replay = True
    replay_kind = "frames"        # a FrameRing per game (frame_replay.py), batches per game's head

    def __init__(self, cfg: IQNConfig, observation_space: spaces.Space, action_space: spaces.Space, n_tasks: int,
                 seed: int = 0, device: str = "cpu", action_counts: tuple[int, ...] | None = None):
        if (not isinstance(observation_space, spaces.Box) or observation_space.dtype != np.uint8
                or len(observation_space.shape) != 3 or not isinstance(action_space, spaces.Discrete)):
            raise IncompatibleTasks("iqn needs stacked uint8 frames (a Box of shape [stack, H, W]) and discrete "
                                    f"actions, got {observation_space} / {action_space}")
        torch.set_num_threads(cfg.torch_threads)
        self.cfg = cfg
        self.device = torch_device(device)
        self.action_counts = tuple(action_counts or (int(action_space.n),) * n_tasks)
        shape = observation_space.shape
        self.frame_shape = shape[1:]
        self.stack = shape[0]
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.online = IQNNetwork(shape, self.action_counts, cfg.quantile_embedding_dim, cfg.width, cfg.torso)
        self.target = IQNNetwork(shape, self.action_counts, cfg.quantile_embedding_dim, cfg.width, cfg.torso)
        self.target.load_state_dict(self.online.state_dict())
        self.target.requires_grad_(False)
        self.online.to(self.device)
        self.target.to(self.device)
        self.inference_dtype = "float32"     # runtime.inference_dtype, set by make_algorithm (acting only)
        self._acting: IQNNetwork | None = None          # the online network in inference_dtype
        self._acting_stale = True
        self.env_steps = 0
        self.updates = 0
        self.warm_from = 0          # where the current warm-up began (td3.TD3.warm_from)

    @functools.cached_property
    def opt(self) -> torch.optim.Optimizer:
        """Made on first use, in the learner (td3.TD3.actor_opt says why)."""
        return torch.optim.Adam(self.online.parameters(), lr=self.cfg.lr, eps=self.cfg.adam_eps)

    def make_optimizers(self) -> None:
        """Make the optimizer now (td3.TD3.make_optimizers)."""
        self.opt

    @property
    def batch_size(self) -> int:
        return self.cfg.batch_size

    @property
    def size(self) -> str:
        n = sum(p.numel() for p in self.online.parameters())
        return f"{len(self.action_counts)} heads ({', '.join(map(str, self.action_counts))} actions), {n:,} parameters"

    def trainable_parameters(self, games: list[int]) -> int:
        """The online network's parameters that training on `games` can change: the shared body and
        those games' heads (a per-task policy never trains the other heads). Paper A.4 sizes each
        strategy's network so that these, summed over its policies, match."""
        heads = {id(p) for head in self.online.heads for p in head.parameters()}
        body = sum(p.numel() for p in self.online.parameters() if id(p) not in heads)
        return body + sum(p.numel() for g in games for p in self.online.heads[g].parameters())

    # ---------------------------------------------------------------- acting

    def epsilon(self) -> float:
        """Linear from epsilon_start to epsilon_end over epsilon_decay_steps after min_replay (Dopamine);
        epsilon_start again while a warm-up begun later (warm_again) lasts."""
        c = self.cfg
        if self.env_steps - self.warm_from < c.min_replay:
            return c.epsilon_start
        t = min(1.0, max(0.0, (self.env_steps - c.min_replay) / c.epsilon_decay_steps))
        return c.epsilon_start + t * (c.epsilon_end - c.epsilon_start)

    def act(self, obs: np.ndarray, task: int, explore: bool, rng: np.random.Generator) -> int:
        return int(self.act_batch(np.asarray(obs)[None], np.array([task]), explore, rng)[0])

    def act_batch(self, obs: np.ndarray, tasks: np.ndarray, explore: bool, rng: np.random.Generator) -> np.ndarray:
        """Epsilon-greedy actions for the stacks `obs` (row i on game `tasks[i]`): one draw per row decides
        exploring, the greedy rows share one pass through the body and each game's rows its head."""
        eps = self.epsilon() if explore else self.cfg.epsilon_eval
        tasks = np.asarray(tasks, np.int64)
        counts = np.asarray(self.action_counts)[tasks]
        explores = rng.random(len(tasks)) < eps
        actions = np.zeros(len(tasks), np.int64)
        if explores.any():
            actions[explores] = rng.integers(counts[explores])
        greedy = np.flatnonzero(~explores)
        if greedy.size:
            taus = torch.from_numpy(rng.random((greedy.size, self.cfg.num_quantile_samples), np.float32)).to(self.device)
            with torch.no_grad():
                # the body in inference_dtype; the heads (512 x actions) and the mean over the quantile
                # samples in float32: rounding the action values to bfloat16 flips near-ties (97.7%
                # agreement with float32 acting against 99.7%, docs/results.md)
                h = self._acting_net().body(torch.as_tensor(np.asarray(obs)[greedy], device=self.device), taus).float()
                for task in np.unique(tasks[greedy]):
                    rows = np.flatnonzero(tasks[greedy] == task)
                    q = self.online.heads[task](h[torch.as_tensor(rows, device=self.device)]).mean(1)
                    actions[greedy[rows]] = q.argmax(1).cpu().numpy()
        return actions

    def _acting_net(self) -> IQNNetwork:
        """The network acting runs: the online one in float32, else a copy of it in inference_dtype, its weights
        cast once per change of the online ones (not once per forward pass, as autocast does: 1.4x faster
        for a CPU batch of 8 in bfloat16, docs/results.md)."""
        if self.inference_dtype == "float32":
            return self.online
        if self._acting is None:
            self._acting = self.online.acting_copy(INFERENCE_DTYPES[self.inference_dtype])
        elif self._acting_stale:
            self._acting.refresh(self.online)
        self._acting_stale = False
        return self._acting

    # ---------------------------------------------------------------- learning

    def on_env_step(self) -> int:
        """Count a step; copy the target every target_update_period steps; one update every update_period."""
        c = self.cfg
        self.env_steps += 1
        if self.env_steps % c.target_update_period == 0:
            self.target.load_state_dict(self.online.state_dict())
        return int(self.env_steps - self.warm_from > c.min_replay and self.env_steps % c.update_period == 0)

    def warm_again(self) -> int:
        """Warm up again from here (its replay is empty though it has trained): min_replay steps at
        epsilon_start with no updates, as a fresh policy plays. Returns the steps of the warm-up."""
        self.warm_from = self.env_steps
        return self.cfg.min_replay

    def learn(self, batch: StackedBatch, rng: np.random.Generator) -> dict[str, float]:
        """One update on a batch from one game's buffer (its task id picks the head)."""
        c = self.cfg
        task = int(batch.task[0])
        b = len(batch.action)
        dev = self.device
        # Copies: batches from a replay actor arrive as read-only views of Ray's object store.
        obs = torch.tensor(batch.obs, device=dev)
        next_obs = torch.tensor(batch.next_obs, device=dev)
        action = torch.tensor(batch.action, device=dev)
        reward = torch.tensor(batch.reward, device=dev).unsqueeze(1)
        discount = torch.tensor(batch.discount, device=dev).unsqueeze(1)
        taus = torch.from_numpy(rng.random((b, c.num_tau_samples), np.float32)).to(dev)
        taus_next = torch.from_numpy(rng.random((b, c.num_tau_prime_samples), np.float32)).to(dev)
        taus_act = torch.from_numpy(rng.random((b, c.num_quantile_samples), np.float32)).to(dev)
        with torch.no_grad():
            best = self.target(next_obs, taus_act, task).mean(1).argmax(1)                       # [B]
            z_next = self.target(next_obs, taus_next, task)                                      # [B, N', A]
            z_next = z_next.gather(2, best.view(b, 1, 1).expand(b, c.num_tau_prime_samples, 1)).squeeze(2)
            target = reward + discount * z_next
        z = self.online(obs, taus, task)
        z = z.gather(2, action.view(b, 1, 1).expand(b, c.num_tau_samples, 1)).squeeze(2)         # [B, N]
        loss = quantile_huber_loss(z, target, taus, c.kappa).mean()
        if not bool(torch.isfinite(loss)):
            return {"nonfinite_loss": 1.0}
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        self._acting_stale = True
        self.updates += 1
        return {"quantile_loss": loss.item()}

    # ---------------------------------------------------------------- state

    def get_state(self) -> PolicyState:
        arrays = {**module_arrays("online", self.online), **module_arrays("target", self.target),
                  **optimizer_arrays("opt", self.opt)}
        return PolicyState(arrays, counters(self))

    def acting_state(self) -> PolicyState:
        """What acting needs (the online network and the counters the epsilon schedule reads)."""
        return acting_record("online", self.online, self)

    def load_acting_state(self, state: PolicyState) -> None:
        load_acting_record("online", self.online, self, state)
        self._acting_stale = True

    def set_state(self, state: PolicyState) -> None:
        a = state.arrays
        load_module("online", self.online, a)
        load_module("target", self.target, a)
        load_optimizer("opt", self.opt, a)
        self._acting_stale = True
        load_counters(self, state.counters)
