"""`emcluster bench envs`: env steps/s of each custom BipedalWalker task against stock
BipedalWalker-v3, interleaved; the lowest ratio."""

from __future__ import annotations

import statistics
import time

import numpy as np

from emcluster_dist.runner import load_config
from emcluster_dist.types import UsageError


def _env_steps_per_s(env, steps: int, seed: int) -> float:
    """Env steps per second under uniform random actions, resets on episode ends included."""
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (steps, *env.action_space.shape)).astype(np.float32)
    env.reset(seed=seed)
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def envs(args) -> int:
    """Env steps/s of every custom BipedalWalker task against stock BipedalWalker-v3 (gym.make, as users
    make it), measured interleaved in one process, median of the repeats."""
    import gymnasium as gym

    from emcluster_dist.tasks import make_task_set

    if args.repeats < 1 or args.steps < 1:
        raise UsageError("--repeats and --steps: must be >= 1")
    paths = [args.config] if args.config else ["bipedal_track", "bipedal_legs"]
    sets = [make_task_set(load_config(p, args.set)[0].tasks) for p in paths]
    if not all(ts.kind.startswith("bipedal") for ts in sets):
        raise UsageError("bench envs: needs a bipedal_track or bipedal_legs config")
    walkers = [(ts.names[t], ts.make_env(t, "train")) for ts in sets for t in range(len(ts.names))]
    stock = gym.make("BipedalWalker-v3")
    print(f"env benchmark: {args.steps:,} random-action steps per measurement (resets included), "
          f"median of {args.repeats}, interleaved with stock BipedalWalker-v3")
    rates: dict[str, list[float]] = {name: [] for name, _ in walkers}
    rates["stock"] = []
    for repeat in range(args.repeats):
        for name, env in [("stock", stock), *walkers]:
            rates[name].append(_env_steps_per_s(env, args.steps, seed=repeat))
    base = statistics.median(rates["stock"])
    print(f"{'stock BipedalWalker-v3':24s} {base:8.0f} steps/s")
    worst = min(statistics.median(rates[name]) for name, _ in walkers) / base
    for name, _ in walkers:
        med = statistics.median(rates[name])
        print(f"{name:24s} {med:8.0f} steps/s   ratio {med / base:.2f}")
    print(f"lowest ratio {worst:.2f}   (target >= 0.8)")
    return 0
