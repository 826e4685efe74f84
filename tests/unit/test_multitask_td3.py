"""Multi-head and PCGrad TD3: sizes, per-task layers, the projection, per-task replay, and a run."""

import numpy as np
import pytest
import torch
from gymnasium import spaces

from emcluster_dist import config as C
from emcluster_dist.algorithms.multitask_td3 import (MultiHeadTD3, MultiTaskTD3, PCGradTD3, TaskNet, matched_hidden,
                                                      pcgrad, task_gradients, td3_parameters)
from emcluster_dist.algorithms.td3 import TD3, parameter_count
from emcluster_dist.algorithms.multitask_td3 import MultiHeadTD3Config, PCGradTD3Config
from emcluster_dist.algorithms.td3 import TD3Config
from emcluster_dist.replay import ReplayStore
from emcluster_dist.types import TransitionBatch

from conftest import CONFIGS, PENDULUM, run_inline


OBS = spaces.Box(-1.0, 1.0, (3,), np.float32)

ACT = spaces.Box(-2.0, 2.0, (1,), np.float32)


def rows(tasks, seed=0):
    tasks = np.asarray(tasks, np.int16)
    n = len(tasks)
    rng = np.random.default_rng(seed)
    return TransitionBatch(rng.uniform(-1, 1, (n, 3)).astype(np.float32), rng.uniform(-2, 2, (n, 1)).astype(np.float32),
                           rng.normal(size=n).astype(np.float32), rng.uniform(-1, 1, (n, 3)).astype(np.float32),
                           np.zeros(n, bool), tasks)


def grouped(tasks, b=8, seed=0):
    """A multi-task batch: b rows of each task in `tasks`, task by task."""
    return rows(np.repeat(tasks, b), seed)


def test_td3_parameter_formula_matches_the_modules():
    algo = TD3(TD3Config(), OBS, ACT, 7)
    assert parameter_count(algo.actor, algo.critic1, algo.critic2) == td3_parameters(3, 1, [64, 64]) == 13_571


@pytest.mark.parametrize("cls,cfg,width", [(MultiHeadTD3, MultiHeadTD3Config(), 182),
                                           (PCGradTD3, PCGradTD3Config(), 129)])
def test_the_first_layer_is_widened_to_at_least_four_td3_agents(cls, cfg, width):
    algo = cls(cfg, OBS, ACT, 7)
    count = parameter_count(algo.actor, algo.critic1, algo.critic2)
    target = 4 * 13_571
    assert algo.hidden[0] == width and count >= target
    smaller = td3_parameters(3, 1, [width - 1, *algo.hidden[1:]], 7, algo.task_layers)
    assert smaller < target                        # the smallest width that reaches it
    assert count == td3_parameters(3, 1, algo.hidden, 7, algo.task_layers)
    assert f"{count:,} parameters" in algo.size


def test_match_policies_zero_keeps_the_widths():
    assert matched_hidden(3, 1, 7, {0, 2}, [96, 64], 0, [64, 64]) == [96, 64]
    assert cls_hidden(MultiHeadTD3, match_policies=0) == [96, 64]
    assert matched_hidden(3, 1, 7, {0, 2}, [500, 64], 4, [64, 64]) == [500, 64]    # already larger


def cls_hidden(cls, **kw):
    return cls(MultiHeadTD3Config(**kw), OBS, ACT, 7).hidden


@pytest.mark.parametrize("cls,cfg", [(MultiHeadTD3, MultiHeadTD3Config(warmup_steps=0)),
                                     (PCGradTD3, PCGradTD3Config(warmup_steps=0))])
def test_the_task_id_picks_its_own_output_layer(cls, cfg):
    algo = cls(cfg, OBS, ACT, 4)
    obs = np.zeros(3, np.float32)
    before = [algo.act(obs, t, False, np.random.default_rng(0))[0] for t in range(4)]
    with torch.no_grad():
        algo.actor.biases[-1][2].fill_(10.0)         # task 2's output bias: tanh -> +1 -> the upper bound
    after = [algo.act(obs, t, False, np.random.default_rng(0))[0] for t in range(4)]
    assert after[2] == pytest.approx(2.0, abs=1e-5) and before[2] != pytest.approx(2.0, abs=1e-3)
    assert after[:2] + after[3:] == before[:2] + before[3:]


def test_multihead_has_per_task_input_and_output_layers_and_shared_middle():
    algo = MultiHeadTD3(MultiHeadTD3Config(), OBS, ACT, 7)
    assert algo.actor.per_task == [True, False, True]
    assert tuple(algo.actor.weights[0].shape) == (7, 3, 182) and tuple(algo.actor.weights[1].shape) == (64, 182)
    assert PCGradTD3(PCGradTD3Config(), OBS, ACT, 7).critic1.per_task == [False, False, True]


def test_an_update_moves_the_shared_layers_and_only_the_sampled_tasks_layers():
    algo = MultiHeadTD3(MultiHeadTD3Config(policy_delay=1, batch_size=8), OBS, ACT, 4)
    w0 = algo.critic1.weights[0].detach().clone()
    shared0 = algo.critic1.weights[1].detach().clone()
    algo.learn(grouped([0, 2]), np.random.default_rng(0))
    w1 = algo.critic1.weights[0].detach()
    assert not torch.equal(w0[0], w1[0]) and not torch.equal(w0[2], w1[2])
    assert torch.equal(w0[1], w1[1]) and torch.equal(w0[3], w1[3])
    assert not torch.equal(shared0, algo.critic1.weights[1])


def test_a_batch_must_hold_batch_size_rows_per_task():
    algo = MultiHeadTD3(MultiHeadTD3Config(batch_size=8), OBS, ACT, 4)
    with pytest.raises(ValueError, match="batch_size=8 rows per task"):
        algo.learn(rows([0] * 12), np.random.default_rng(0))


def test_state_round_trip_and_same_seed_same_updates():
    a = PCGradTD3(PCGradTD3Config(batch_size=8), OBS, ACT, 3, seed=1)
    b = PCGradTD3(PCGradTD3Config(batch_size=8), OBS, ACT, 3, seed=2)
    for i in range(4):
        a.learn(grouped([0, 1, 2], seed=i), np.random.default_rng(i))
    b.set_state(a.get_state())
    assert a.learn(grouped([0, 2], seed=9), np.random.default_rng(9)) == b.learn(grouped([0, 2], seed=9),
                                                                                  np.random.default_rng(9))


def test_pcgrad_projects_conflicting_gradients_by_hand():
    g = torch.tensor([[1.0, 0.0], [-1.0, 1.0]])
    # g1.g2 = -1 < 0: g1' = g1 + (1/2) g2 = [0.5, 0.5]; g2' = g2 + (1/1) g1 = [0, 1]; sum [0.5, 1.5]
    torch.testing.assert_close(pcgrad(g, np.random.default_rng(0)), torch.tensor([0.5, 1.5]))
    agree = torch.tensor([[1.0, 0.0], [1.0, 1.0]])
    torch.testing.assert_close(pcgrad(agree, np.random.default_rng(0)), torch.tensor([2.0, 1.0]))
    zero = torch.tensor([[1.0, 2.0], [0.0, 0.0]])
    torch.testing.assert_close(pcgrad(zero, np.random.default_rng(0)), torch.tensor([1.0, 2.0]))


def test_pcgrad_projection_removes_the_conflict_with_three_tasks():
    g = torch.tensor([[1.0, 0.0, 0.0], [-1.0, 1.0, 0.0], [0.0, -1.0, 1.0]])
    for seed in range(5):
        total = pcgrad(g, np.random.default_rng(seed))
        assert total.shape == (3,) and torch.isfinite(total).all()
    # each task's projected gradient no longer points against the task it was projected off last
    out = g.clone()
    out[0] -= (out[0] @ g[1]) / (g[1] @ g[1]) * g[1]
    assert float(out[0] @ g[1]) == pytest.approx(0.0, abs=1e-6)


def test_one_pass_task_gradients_equal_one_backward_per_task():
    torch.manual_seed(0)
    net = TaskNet(4, [16, 8], 2, n_tasks=3, task_layers={2})
    net.tap = True
    x, groups = torch.randn(3, 5, 4), torch.tensor([2, 0, 1])
    out = net(x, groups)
    losses = (out ** 2).mean(dim=(1, 2)) + out.sum(dim=(1, 2))
    shared = net.shared_parameters()
    slow = torch.stack([torch.cat([g.flatten() for g in torch.autograd.grad(losses[i], shared, retain_graph=True)])
                        for i in range(3)])
    summed = torch.autograd.grad(losses.sum(), net.task_parameters(), retain_graph=True)
    fast, own = task_gradients([net], losses)
    assert fast.shape == (3, 16 * 4 + 16 + 8 * 16 + 8)
    torch.testing.assert_close(fast, slow, rtol=1e-5, atol=1e-6)
    for a, b in zip(own, summed):
        torch.testing.assert_close(a, b)


def summing_twin(seed, **kw):
    """A PCGrad-shaped network that sums task gradients without projecting."""
    algo = PCGradTD3(PCGradTD3Config(**kw), OBS, ACT, 3, seed=seed)
    algo._step = lambda opt, losses, rng: MultiTaskTD3._step(algo, opt, losses, rng)
    return algo


def test_pcgrad_equals_the_plain_sum_for_one_task_and_differs_under_conflict():
    kw = dict(batch_size=16, policy_delay=1, match_policies=0, hidden=[32, 32])
    one = [PCGradTD3(PCGradTD3Config(**kw), OBS, ACT, 3, seed=4), summing_twin(4, **kw)]
    for algo in one:
        for i in range(3):
            algo.learn(grouped([1], 16, seed=i), np.random.default_rng(i))
    for p, q in zip(one[0].actor.parameters(), one[1].actor.parameters()):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6)
    many = [PCGradTD3(PCGradTD3Config(**kw), OBS, ACT, 3, seed=4), summing_twin(4, **kw)]
    for algo in many:
        for i in range(3):
            algo.learn(grouped([0, 1, 2], 16, seed=i), np.random.default_rng(i))
    diff = max(float((p - q).detach().abs().max()) for p, q in zip(many[0].critic1.shared_parameters(),
                                                          many[1].critic1.shared_parameters()))
    assert diff > 1e-6


def test_per_task_replay_lays_batches_out_task_by_task():
    store = ReplayStore(4, (3,), (1,), n_tasks=3)
    store.add(rows([0, 2, 2, 0, 2, 2, 2]))           # task 2 overflows its ring of 4
    assert [len(r) for r in store.rings] == [2, 0, 4] and len(store) == 6
    got = store.sample(2, 3, np.random.default_rng(0))
    assert got.task.tolist() == [0, 0, 0, 2, 2, 2, 0, 0, 0, 2, 2, 2]
    src = rows([0, 2, 2, 0, 2, 2, 2])
    for r, t in zip(got.reward, got.task):
        assert r in src.reward[src.task == t]
    with pytest.raises(ValueError, match="empty"):
        ReplayStore(4, (3,), (1,), n_tasks=2).sample(1, 1, np.random.default_rng(0))


def test_shared_replay_is_unchanged_by_the_layout():
    store = ReplayStore(10, (3,), (1,))
    store.add(rows([0, 1, 2, 1]))
    assert len(store.rings) == 1 and len(store.sample(3, 2, np.random.default_rng(0))) == 6


def test_config_checks():
    with pytest.raises(C.ConfigError, match="at least two hidden layers"):
        C.from_dict({"tasks": {"kind": "pendulum"}, "algorithm": {"kind": "multihead_td3", "hidden": [64]}})
    with pytest.raises(C.ConfigError, match="runtime.learner_gpus: tabular_q runs on the CPU"):
        C.from_dict({"runtime": {"learner_gpus": 0.5}})
    with pytest.raises(C.ConfigError, match="whole number"):
        C.from_dict({"tasks": {"kind": "pendulum"}, "algorithm": {"kind": "td3"}, "runtime": {"learner_gpus": 1.5}})


@pytest.mark.parametrize("kind", ["multihead_td3", "pcgrad_td3"])
def test_a_single_policy_run_trains_every_task_from_its_own_ring(kind):
    # the algorithm's kind first: setting it starts its section from that kind's defaults
    summary, obs, _, workers = run_inline(CONFIGS / "pendulum.yaml", f"algorithm.kind={kind}", *PENDULUM,
                                          "em.strategy=single", "algorithm.batch_size=16", "em.iterations=2",
                                          "tasks.eval_max_steps=20", "tasks.train_max_steps=50")
    learner = workers.learners[0]
    assert sum(len(r) for r in learner.replay.service.store.rings) == summary["env_steps"]
    assert all(len(r) > 0 for r in learner.replay.service.store.rings)
    assert learner.algo.updates > 0 and len(summary["returns"]) == 2
