import numpy as np
import pytest
import torch
from gymnasium import spaces

from emcluster_dist.algorithms import IncompatibleTasks
from emcluster_dist.algorithms.td3 import TD3
from emcluster_dist.algorithms.td3 import TD3Config
from emcluster_dist.types import TransitionBatch


OBS = spaces.Box(-1.0, 1.0, (3,), np.float32)

ACT = spaces.Box(-2.0, 2.0, (1,), np.float32)


def td3(seed=0, **kw):
    return TD3(TD3Config(**kw), OBS, ACT, n_tasks=1, seed=seed)


def random_batch(n=32, terminated=False, seed=0):
    rng = np.random.default_rng(seed)
    return TransitionBatch(rng.uniform(-1, 1, (n, 3)).astype(np.float32), rng.uniform(-2, 2, (n, 1)).astype(np.float32),
                           rng.normal(size=n).astype(np.float32), rng.uniform(-1, 1, (n, 3)).astype(np.float32),
                           np.full(n, terminated), np.zeros(n, np.int16))


def test_actions_are_scaled_to_the_bounds():
    algo = td3(warmup_steps=0)
    with torch.no_grad():
        for p in algo.actor.parameters():
            p.zero_()
        algo.actor.layers[-1].bias.fill_(10.0)            # tanh -> ~+1 -> the upper torque bound
    a = algo.act(np.zeros(3, np.float32), 0, False, np.random.default_rng(0))
    assert a.shape == (1,) and a[0] == pytest.approx(2.0, abs=1e-6)
    algo.actor.layers[-1].bias.data.fill_(0.0)             # tanh(0) = 0 -> the middle of [-2, 2]
    assert algo.act(np.zeros(3, np.float32), 0, False, np.random.default_rng(0))[0] == pytest.approx(0.0)
    explored = [algo.act(np.zeros(3, np.float32), 0, True, np.random.default_rng(i))[0] for i in range(200)]
    assert 0.02 < np.std(explored) < 0.2 and max(map(abs, explored)) <= 2 * 0.5   # sigma 0.05 x half-range 2


def test_warmup_acts_at_random_and_delays_updates():
    algo = td3(warmup_steps=3, update_rate=0.5)
    acts = [algo.act(np.zeros(3, np.float32), 0, True, np.random.default_rng(i))[0] for i in range(50)]
    assert min(acts) < -1.0 and max(acts) > 1.0                                       # uniform over [-2, 2]
    assert [algo.on_env_step() for _ in range(7)] == [0, 0, 0, 0, 1, 0, 1]          # half an update per step
    assert td3(warmup_steps=3, random_warmup=False).act(np.zeros(3, np.float32), 0, False,
                                                        np.random.default_rng(0)).shape == (1,)


def test_termination_cuts_the_target_and_truncation_does_not():
    # With terminated rows the loss is against the bare reward; compare both losses by hand.
    for terminated in (True, False):
        algo = td3(seed=2)
        b = random_batch(terminated=terminated, seed=3)
        obs, nxt = torch.as_tensor(b.obs), torch.as_tensor(b.next_obs)
        act = torch.as_tensor(algo._to_unit(b.action))
        with torch.no_grad():
            q1 = algo.critic1(torch.cat([obs, act], 1))
            q2 = algo.critic2(torch.cat([obs, act], 1))
        m = algo.learn(b, np.random.default_rng(0))
        noise = np.clip(np.random.default_rng(0).normal(0, 0.1, (32, 1)), -0.5, 0.5).astype(np.float32)
        with torch.no_grad():
            a2 = (torch.tanh(algo.actor_target(nxt)) + torch.from_numpy(noise)).clamp(-1, 1)
            # targets moved by tau after the update only if the actor updated (not on update 1)
            qt = torch.min(algo.critic1_target(torch.cat([nxt, a2], 1)), algo.critic2_target(torch.cat([nxt, a2], 1)))
        y = torch.as_tensor(b.reward)[:, None] + (0.0 if terminated else 0.99) * qt
        expected = ((q1 - y) ** 2).mean() + ((q2 - y) ** 2).mean()
        assert m["critic_loss"] == pytest.approx(float(expected), rel=1e-5)


def test_actor_and_targets_update_every_policy_delay_steps():
    algo = td3(policy_delay=3)
    actor0 = [p.clone() for p in algo.actor.parameters()]
    target0 = [p.clone() for p in algo.critic1_target.parameters()]
    logged = [("actor_loss" in algo.learn(random_batch(seed=i), np.random.default_rng(i))) for i in range(6)]
    assert logged == [False, False, True, False, False, True] and algo.updates == 6
    assert any((a != b).any() for a, b in zip(actor0, algo.actor.parameters()))
    assert any((a != b).any() for a, b in zip(target0, algo.critic1_target.parameters()))


def test_state_round_trip_includes_optimizer_and_counters():
    a, b = td3(seed=0), td3(seed=5)
    for i in range(4):
        a.learn(random_batch(seed=i), np.random.default_rng(i))
        a.on_env_step()
    b.set_state(a.get_state())
    assert b.updates == 4 and b.env_steps == 4
    for x, y in zip(a.actor.parameters(), b.actor.parameters()):
        assert torch.equal(x, y)
    ma = a.learn(random_batch(seed=9), np.random.default_rng(9))
    mb = b.learn(random_batch(seed=9), np.random.default_rng(9))
    assert ma == mb                                   # Adam moments came along
    for arr in a.get_state().arrays.values():
        assert arr.dtype != object


def test_same_seed_same_network_other_seed_other_network():
    x = torch.ones(1, 3)
    assert torch.equal(td3(seed=3).actor(x), td3(seed=3).actor(x))
    assert not torch.equal(td3(seed=3).actor(x), td3(seed=4).actor(x))


def test_refuses_discrete_spaces():
    with pytest.raises(IncompatibleTasks, match="continuous"):
        TD3(TD3Config(), spaces.Discrete(3), ACT, 1)
