"""IQN: the quantile Huber loss by hand, per-game heads, schedules, learning on a fixed batch."""

import numpy as np
import pytest
import torch
from gymnasium import spaces

from emcluster_dist import config as C
from emcluster_dist.algorithms import IncompatibleTasks
from emcluster_dist.algorithms.iqn import IQN, quantile_huber_loss
from emcluster_dist.algorithms.iqn import IQNConfig
from emcluster_dist.frame_replay import StackedBatch


OBS = spaces.Box(0, 255, (4, 84, 84), np.uint8)

SMALL = dict(num_tau_samples=8, num_tau_prime_samples=8, num_quantile_samples=8, width=0.25)


def iqn(counts=(3, 7), **kw):
    return IQN(IQNConfig(**{**SMALL, **kw}), OBS, spaces.Discrete(max(counts)), len(counts), seed=0,
               action_counts=counts)


def batch(task=0, b=8, seed=0, n_actions=3):
    rng = np.random.default_rng(seed)
    return StackedBatch(rng.integers(0, 255, (b, 4, 84, 84), dtype=np.uint8), rng.integers(0, n_actions, b),
                        rng.normal(size=b).astype(np.float32), rng.integers(0, 255, (b, 4, 84, 84), dtype=np.uint8),
                        np.full(b, 0.99 ** 3, np.float32), np.full(b, task, np.int16))


def test_quantile_huber_loss_by_hand():
    # inside the Huber threshold: delta = +0.5 (tau 0.25: weight 0.25) and -0.5 (tau 0.75: weight 0.25);
    # Huber 0.125 each; sum over the online quantiles of the mean over the one target: 0.0625
    got = quantile_huber_loss(torch.tensor([[0.0, 1.0]]), torch.tensor([[0.5]]), torch.tensor([[0.25, 0.75]]), 1.0)
    assert got.item() == pytest.approx(0.0625)
    # outside it: delta = 3 -> Huber 2.5, weight 0.1; delta = -2 -> Huber 1.5, weight 0.9; mean (0.25 + 1.35) / 2
    got = quantile_huber_loss(torch.tensor([[0.0]]), torch.tensor([[3.0, -2.0]]), torch.tensor([[0.1]]), 1.0)
    assert got.item() == pytest.approx(0.8)
    # kappa scales the threshold and divides the loss: kappa 2, delta 3 -> 2 (3 - 1) / 2 = 2, weight 0.1
    got = quantile_huber_loss(torch.tensor([[0.0]]), torch.tensor([[3.0]]), torch.tensor([[0.1]]), 2.0)
    assert got.item() == pytest.approx(0.2)


def test_each_game_has_its_own_head_and_only_valid_actions_are_chosen():
    algo = iqn(counts=(3, 7))
    x = torch.zeros(2, 4, 84, 84, dtype=torch.uint8)
    taus = torch.rand(2, 5)
    assert algo.online(x, taus, 0).shape == (2, 5, 3) and algo.online(x, taus, 1).shape == (2, 5, 7)
    obs = np.random.default_rng(0).integers(0, 255, (4, 84, 84), dtype=np.uint8)
    rng = np.random.default_rng(1)
    explored = {algo.act(obs, 0, True, rng) for _ in range(300)}              # epsilon 1 at the start
    assert explored == {0, 1, 2}
    assert {algo.act(obs, 1, True, rng) for _ in range(300)} == set(range(7))
    algo.env_steps = 10**7                                                    # epsilon at its end: mostly greedy
    assert all(algo.act(obs, 0, False, rng) < 3 for _ in range(50))


def test_epsilon_schedule_and_update_and_target_periods():
    algo = iqn(min_replay=100, epsilon_decay_steps=1000, update_period=4, target_update_period=10)
    assert algo.epsilon() == 1.0
    algo.env_steps = 600
    assert algo.epsilon() == pytest.approx(1.0 + 0.5 * (0.01 - 1.0))
    algo.env_steps = 5000
    assert algo.epsilon() == pytest.approx(0.01)
    algo.env_steps = 0
    due = [algo.on_env_step() for _ in range(112)]
    assert sum(due[:100]) == 0 and due[100:] == [0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1]
    with torch.no_grad():
        for p in algo.online.parameters():
            p.add_(1.0)
    for _ in range(8):
        algo.on_env_step()                                                    # step 120: target copied
    for a, b in zip(algo.online.parameters(), algo.target.parameters()):
        assert torch.equal(a, b)


def test_updates_lower_the_loss_on_a_fixed_batch_and_touch_only_that_games_head():
    algo = iqn(counts=(3, 7), lr=1e-3)
    head1 = [p.clone() for p in algo.online.heads[1].parameters()]
    b = batch(task=0)
    losses = [algo.learn(b, np.random.default_rng(i))["quantile_loss"] for i in range(60)]
    assert np.mean(losses[-5:]) < 0.6 * np.mean(losses[:5])      # the target net is fixed: a regression
    assert all(torch.equal(a, c) for a, c in zip(head1, algo.online.heads[1].parameters()))


def test_state_round_trip_and_same_seed_same_network():
    a, b = iqn(), IQN(IQNConfig(**SMALL), OBS, spaces.Discrete(7), 2, seed=5, action_counts=(3, 7))
    for i in range(3):
        a.learn(batch(seed=i), np.random.default_rng(i))
        a.on_env_step()
    b.set_state(a.get_state())
    assert (b.updates, b.env_steps) == (3, 3)
    assert a.learn(batch(seed=9), np.random.default_rng(9)) == b.learn(batch(seed=9), np.random.default_rng(9))
    x, taus = torch.zeros(1, 4, 84, 84, dtype=torch.uint8), torch.full((1, 2), 0.5)
    assert torch.equal(iqn().online(x, taus, 1), iqn().online(x, taus, 1))


def test_refuses_what_is_not_stacked_frames():
    with pytest.raises(IncompatibleTasks, match="stacked uint8 frames"):
        IQN(IQNConfig(), spaces.Box(-1, 1, (3,), np.float32), spaces.Discrete(2), 1)


def test_a_frame_replay_persists_through_its_replay_actor():
    atari = {"tasks": {"kind": "atari"}, "algorithm": {"kind": "iqn"}}
    assert C.from_dict({**atari, "replay": {"persist": True}}).replay.persist
    with pytest.raises(C.ConfigError, match="replay.persist: needs replay.actor"):
        C.from_dict({**atari, "replay": {"persist": True, "actor": False}})


def test_the_quantile_embedding_is_dopamines_cos_pi_i_tau_for_i_1_to_64():
    from emcluster_dist.algorithms.iqn import IQNNetwork

    net = IQNNetwork((4, 84, 84), (3,), embed=64, width=0.25)
    np.testing.assert_allclose(net.freqs.numpy(), np.pi * np.arange(1, 65), rtol=1e-6)
    tau = torch.tensor([[0.5]])
    features = torch.cos(tau.unsqueeze(-1) * net.freqs)[0, 0]
    np.testing.assert_allclose(features[:4].numpy(), [0.0, -1.0, 0.0, 1.0], atol=1e-5)   # cos(pi i / 2), i = 1..4


@pytest.mark.gpu
def test_an_iqn_update_on_cuda_matches_the_cpu_update():
    """The same weights, batch and quantile draws on both devices: the same loss and greedy actions."""
    cfg = IQNConfig(**SMALL)
    cpu = IQN(cfg, OBS, spaces.Discrete(7), 2, seed=0, action_counts=(3, 7))
    gpu = IQN(cfg, OBS, spaces.Discrete(7), 2, seed=0, device="cuda", action_counts=(3, 7))
    assert next(gpu.online.parameters()).is_cuda
    gpu.set_state(cpu.get_state())
    b = batch(task=1, n_actions=7)
    loss_cpu = cpu.learn(b, np.random.default_rng(5))["quantile_loss"]
    loss_gpu = gpu.learn(b, np.random.default_rng(5))["quantile_loss"]
    assert loss_gpu == pytest.approx(loss_cpu, rel=1e-3)
    for obs in b.obs[:4]:
        assert cpu.act(obs, 1, False, np.random.default_rng(1)) == gpu.act(obs, 1, False, np.random.default_rng(1))


def test_bfloat16_acting_runs_a_cast_copy_that_follows_every_change_of_the_weights():
    algo = iqn(counts=(3, 7), min_replay=0)
    algo.inference_dtype = "bfloat16"
    obs = np.random.default_rng(0).integers(0, 255, (6, 4, 84, 84), dtype=np.uint8)
    tasks = np.array([0, 1, 0, 1, 1, 0])
    algo.act_batch(obs, tasks, False, np.random.default_rng(1))
    twin = algo._acting
    assert twin.fc.weight.dtype == torch.bfloat16 and twin.freqs.dtype == torch.float32   # tau * 64 pi in float32
    assert algo.online.fc.weight.dtype == torch.float32                                   # learning stays float32

    def in_sync():
        return all(torch.equal(a, b.to(torch.bfloat16)) for a, b in zip(twin.parameters(), algo.online.parameters()))

    assert in_sync()
    algo.learn(batch(), np.random.default_rng(2))
    assert not in_sync()                              # stale until the next action ...
    algo.act_batch(obs, tasks, False, np.random.default_rng(1))
    assert algo._acting is twin and in_sync()         # ... then cast in place
    other = iqn(counts=(3, 7))
    algo.set_state(other.get_state())
    algo.act_batch(obs, tasks, False, np.random.default_rng(1))
    assert in_sync() and torch.equal(algo.online.fc.weight, other.online.fc.weight)
