import numpy as np
import pytest
import torch
from gymnasium import spaces

from emcluster_dist.algorithms import IncompatibleTasks
from emcluster_dist.algorithms.td3 import TD3
from emcluster_dist.algorithms.td3 import TD3Config
from emcluster_dist.types import TransitionBatch

from conftest import CONFIGS, run_inline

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


@pytest.mark.slow
def test_td3_learns_a_single_pendulum():
    summary, obs, _, _ = run_inline(CONFIGS / "pendulum.yaml", "tasks.lengths=[1.0]", "em.strategy=single",
                                    "em.steps_per_m_step=2000", "em.iterations=9", "algorithm.warmup_steps=1000",
                                    "em.eval_episodes=10")
    returns = [float(r[0, 0]) for _, _, r, _ in obs.e_steps]
    assert returns[0] < -900                        # the untrained actor
    assert returns[-1] >= -200, returns              # at the end (docs/results.md: the same run on Ray)


@pytest.mark.ray
@pytest.mark.slow
def test_bench_walker_runs_both_sides_to_one_picture_and_continues_where_it_stopped(tmp_path):
    """`emcluster bench walker` at a toy budget: this system's TD3 on Ray (a subprocess) and
    Stable-Baselines3's, a curve point per T_M each, one picture; run again, it finds both finished
    and trains nothing more. SB3 writes its logger into the output, not the system's temp directory."""
    import json
    import os
    import subprocess
    import sys

    from conftest import ROOT

    import shutil
    import tempfile
    from pathlib import Path

    out = tmp_path / "walker"
    tmp = Path(tempfile.mkdtemp(prefix="w", dir="/tmp"))       # short: Ray's socket paths live under it
    args = [sys.executable, "-m", "emcluster_dist", "bench", "walker", "walker_stock", "--steps", "1000",
            "--out", str(out), *[x for kv in ("em.steps_per_m_step=1000", "algorithm.warmup_steps=500",
                                             "algorithm.hidden=[32,32]", "em.eval_episodes=1",
                                             "tasks.eval_max_steps=200", "runtime.num_cpus=2")
                                 for x in ("--set", kv)]]
    env = {**os.environ, "TMPDIR": str(tmp), "PYTHONUNBUFFERED": "1"}
    first = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=400)
    assert first.returncode == 0, first.stderr[-3000:]
    curve = json.loads((out / "sb3" / "curve.json").read_text())
    assert [s for s, _ in curve] == [1000]
    assert "at the budget: emcluster_dist" in first.stdout and (out / "walker.png").stat().st_size > 10_000
    assert json.loads((out / "emcluster" / "summary.json").read_text())["env_steps"] >= 1000
    assert not list(tmp.glob("SB3-*"))
    shutil.rmtree(tmp, ignore_errors=True)
    again = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=200)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "sb3: continuing from 1,000 steps" in again.stdout and " sb3: " not in again.stdout.split("continuing")[1]
