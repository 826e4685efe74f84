"""`emcluster bench random`: random play's score per task, measured here: the floor a learning curve is
judged against (docs/results.md's Atari game), with the config's own environment (Atari: sticky actions,
frame skip, the episode cap) and uniform actions over each task's action set (a game's minimal set;
a box's bounds for continuous actions)."""

from __future__ import annotations

import time

import numpy as np

from emcluster_dist.runner import load_config
from emcluster_dist.types import UsageError


def random_play(args) -> int:
    """Per task of the config: the mean return of `--repeats` x 10 random-play episodes (each from a
    fresh seeded start state) with its standard error, the mean episode length and env steps/s; the
    human-normalised score where the task has reference scores (Atari)."""
    from emcluster_dist.tasks.scores import normaliser

    if args.repeats < 1:
        raise UsageError("--repeats: must be >= 1")
    from gymnasium import spaces

    cfg, task_set = load_config(args.config or "atari_one", args.set)
    space = task_set.action_space
    counts = getattr(task_set, "action_counts", None)      # Atari, MinAtar: each game's own minimal set
    if not isinstance(space, (spaces.Discrete, spaces.Box)):
        raise UsageError(f"bench random: {cfg.tasks.kind} tasks' actions ({space}) are neither discrete nor a box")
    episodes = 10 * args.repeats
    score = normaliser(cfg.tasks.kind)
    print(f"random play: {len(task_set.names)} task(s) of {cfg.name}, {episodes} episodes each, uniform actions, "
          f"seed {cfg.seed}")
    print(f"{'task':<20} {'mean return':>12} {'+- s.e.':>9} {'episode steps':>14} {'env steps/s':>12}"
          + (f" {score.tag:>8}" if score else ""))
    rng = np.random.default_rng([cfg.seed, 0x7A4D])
    for t, name in enumerate(task_set.names):
        env = task_set.make_env(t, "eval")
        returns, steps, start = [], 0, time.perf_counter()
        for _ in range(episodes):
            env.reset(seed=int(rng.integers(2**31)))
            total, done = 0.0, False
            while not done:
                if isinstance(space, spaces.Box):
                    action = rng.uniform(space.low, space.high).astype(space.dtype)
                else:
                    action = int(rng.integers(counts[t] if counts else space.n))
                _, reward, term, trunc, _ = env.step(action)
                total, steps, done = total + float(reward), steps + 1, term or trunc
            returns.append(total)
        env.close()
        mean, se = float(np.mean(returns)), float(np.std(returns, ddof=1) / np.sqrt(len(returns)))
        line = (f"{name:<20} {mean:>12.2f} {se:>9.2f} {steps / episodes:>14,.0f} "
                f"{steps / (time.perf_counter() - start):>12,.0f}")
        if score:
            normalised = score.score(name, mean)
            line += f" {normalised:>8.4f}" if normalised is not None else f" {'-':>8}"
        print(line, flush=True)
    return 0
