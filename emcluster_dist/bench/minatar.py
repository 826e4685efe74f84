"""`emcluster bench minatar`: MinAtar's random-play scores and env steps/s per game, IQN updates/s at
several quantile sample counts and acting's cost per batch, in one process."""

from __future__ import annotations

import time

import numpy as np

from emcluster_dist import config as config_mod
from emcluster_dist.runner import load_config
from emcluster_dist.types import UsageError


def minatar(args) -> int:
    """MinAtar's costs and reference scores, in one process: per game, random play's mean return
    (uniform actions over the game's minimal set, the config's sticky actions and episode cap) and env
    steps/s; IQN updates/s at several quantile sample counts (N = N', batches of the config's size from a
    ring of random play) and acting's cost per batch of rows. What a MinAtar config's update period and
    quantile counts are chosen from (docs/results.md)."""
    import torch

    from emcluster_dist.algorithms import make_algorithm
    from emcluster_dist.frame_replay import FrameRing

    if args.repeats < 1 or args.steps < 1:
        raise UsageError("--repeats and --steps: must be >= 1")
    cfg, task_set = load_config(args.config or "minatar", args.set)
    if cfg.tasks.kind != "minatar" or cfg.algorithm.kind != "iqn":
        raise UsageError("bench minatar: needs tasks.kind minatar and algorithm.kind iqn")
    a = cfg.algorithm
    torch.set_num_threads(a.torch_threads)
    rng = np.random.default_rng(0)
    episodes = args.repeats * 20
    print(f"MinAtar benchmark: {len(task_set.names)} games, random play {episodes} episodes per game "
          f"(sticky {cfg.tasks.sticky_actions:g}, cap {cfg.tasks.max_episode_steps:,}); IQN batch {a.batch_size}, "
          f"K={a.num_quantile_samples}, torch threads {a.torch_threads}")
    print(f"{'game':<16} {'random return':>14} {'+-':>6} {'episode steps':>13} {'env steps/s':>11}")
    ring = FrameRing(max(1000, args.steps), task_set.observation_space.shape[1:], 1)
    for t, name in enumerate(task_set.names):
        env = task_set.make_env(t, "eval")
        returns, steps, start = [], 0, time.perf_counter()
        for episode in range(episodes):
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            total, done = 0.0, False
            while not done:
                action = int(rng.integers(task_set.action_counts[t]))
                nxt, reward, term, trunc, _ = env.step(action)
                if t == 0 and len(ring) < ring.capacity:
                    ring.add(obs, action, reward, nxt, term, trunc)
                total, steps, obs, done = total + reward, steps + 1, nxt, term or trunc
            returns.append(total)
        rate = steps / (time.perf_counter() - start)
        print(f"{name:<16} {np.mean(returns):>14.3f} {np.std(returns) / np.sqrt(len(returns)):>6.3f} "
              f"{steps / episodes:>13.1f} {rate:>11,.0f}", flush=True)
    print(f"{'N = N_prime':<12} {'updates/s':>10} {'ms/update':>10}   (batch {a.batch_size}, a ring of {len(ring):,} "
          f"steps of {task_set.names[0]})")
    for n in (8, 16, 32, 64):
        c = config_mod.load(args.config or "minatar",
                            [*args.set, f"algorithm.num_tau_samples={n}", f"algorithm.num_tau_prime_samples={n}"])
        algo = make_algorithm(c.algorithm, task_set, seed=0)
        batches = [ring.sample(a.batch_size, a.n_step, a.gamma, rng) for _ in range(4 + 8 * args.repeats)]
        for b in batches[:4]:
            algo.learn(b, rng)
        start = time.perf_counter()
        for b in batches[4:]:
            algo.learn(b, rng)
        per = (time.perf_counter() - start) / (len(batches) - 4)
        print(f"{n:<12} {1 / per:>10.1f} {per * 1e3:>10.2f}", flush=True)
    algo = make_algorithm(a, task_set, seed=0)
    obs = np.stack([ring.sample(1, 1, 1.0, rng).obs[0] for _ in range(16)])
    for rows in (1, 16):
        start = time.perf_counter()
        for _ in range(50 * args.repeats):
            algo.act_batch(obs[:rows], np.zeros(rows, np.int64), False, rng)
        per = (time.perf_counter() - start) / (50 * args.repeats)
        print(f"acting, {rows:>2} rows per forward pass (K={a.num_quantile_samples}): {per * 1e3:.2f} ms "
              f"({rows / per:,.0f} steps/s)")
    return 0
