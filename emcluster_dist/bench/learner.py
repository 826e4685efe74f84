"""`emcluster bench learner`: TD3 env steps/s (updates included) of (a) a learner actor with its
replay actor on Ray, (b) the same Learner in a bare in-process loop, (c) Stable-Baselines3 TD3 with
the same sizes; with the ratios a/b, a/c."""

from __future__ import annotations

import statistics
import time

import numpy as np

from emcluster_dist import config as config_mod
from emcluster_dist.runner import load_config
from emcluster_dist.types import UsageError


def _sb3_steps_per_s(cfg, steps: int, seed: int) -> float:
    """Stable-Baselines3 TD3 on Pendulum-v1 with the config's sizes; steps/s after its warm-up."""
    import gymnasium as gym
    import torch

    from emcluster_dist.bench.walker import sb3_td3

    a = cfg.algorithm
    torch.set_num_threads(a.torch_threads)
    model = sb3_td3(a, gym.make("Pendulum-v1"), seed)
    model.learn(a.warmup_steps + 200)                      # past its warm-up, as the others are
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def learner(args) -> int:
    from emcluster_dist.learner import Learner
    from emcluster_dist.runtime import cluster
    from emcluster_dist.runtime.ray_workers import RayWorkers

    if args.repeats < 1 or args.steps < 1:
        raise UsageError("--repeats and --steps: must be >= 1")
    try:
        import stable_baselines3  # noqa: F401
        have_sb3 = True
    except ImportError:
        have_sb3 = False
    overrides = ["tasks.lengths=[1.0]", "em.strategy=single", "runtime.evaluators=1", *args.set,
                 "replay.persist=false"]                # no run directory: nothing on disk to resume
    cfg, _ = load_config(args.config or "pendulum", overrides)
    if cfg.algorithm.kind != "td3":
        raise UsageError(f"bench learner: needs algorithm.kind td3, got {cfg.algorithm.kind}")
    warm = config_mod.load(args.config or "pendulum",
                           [*overrides, f"em.steps_per_m_step={cfg.algorithm.warmup_steps + 200}"])
    assignment = np.zeros(1, dtype=np.int64)
    print(f"learner benchmark: TD3 {cfg.algorithm.hidden}, batch {cfg.algorithm.batch_size}, "
          f"{cfg.algorithm.update_rate:g} updates per step, {args.steps:,} timed steps after a "
          f"{cfg.algorithm.warmup_steps:,}-step warm-up, torch threads {cfg.algorithm.torch_threads}, "
          f"median of {args.repeats}, the three interleaved")
    rates: dict[str, list[float]] = {"a": [], "b": [], "c": []}
    cluster.connect(cfg.runtime)
    try:
        for repeat in range(args.repeats):
            workers = RayWorkers.start(warm, 1)
            try:
                workers.train(0, assignment)                 # warm-up: fills replay, first updates
                start = time.perf_counter()
                steps = workers.train_one(0, 1, assignment, args.steps).env_steps
                rates["a"].append(steps / (time.perf_counter() - start))
            finally:
                workers.close()
            bare = Learner(warm, 0)
            bare.train(0, assignment)
            start = time.perf_counter()
            steps = bare.train(1, assignment, args.steps).env_steps
            rates["b"].append(steps / (time.perf_counter() - start))
            if have_sb3:
                rates["c"].append(_sb3_steps_per_s(cfg, args.steps, seed=repeat))
            print(f"  repeat {repeat}: a {rates['a'][-1]:.0f}  b {rates['b'][-1]:.0f}  "
                  f"c {rates['c'][-1]:.0f}" if have_sb3 else
                  f"  repeat {repeat}: a {rates['a'][-1]:.0f}  b {rates['b'][-1]:.0f}", flush=True)
    finally:
        cluster.shutdown()
    med = {k: statistics.median(v) for k, v in rates.items() if v}
    print(f"(a) learner actor + replay actor on Ray: {med['a']:8.1f} env steps/s")
    print(f"(b) same TD3, bare in-process loop:      {med['b']:8.1f} env steps/s")
    if have_sb3:
        print(f"(c) Stable-Baselines3 TD3, Pendulum-v1:  {med['c']:8.1f} env steps/s")
    print(f"a/b = {med['a'] / med['b']:.2f}   (target >= 0.9)")
    if have_sb3:
        print(f"a/c = {med['a'] / med['c']:.2f}   (target >= 1.5)")
    else:
        print("a/c: Stable-Baselines3 is not installed (make install installs it: requirements/dev.lock)")
    return 0
