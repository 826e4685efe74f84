"""`emcluster bench colocation`: seconds per replay batch a learner fetches from a replay actor on its
own node against one on another node, on a two-node local cluster."""

from __future__ import annotations

import statistics

import numpy as np

from emcluster_dist.runner import load_config
from emcluster_dist.types import RunError, UsageError


def colocation(args) -> int:
    """Seconds per replay batch a learner fetches from a replay actor on its own node (as the placement
    plan puts them) against one on another node, on a two-node local cluster, same run."""
    from emcluster_dist.algorithms import make_algorithm
    from emcluster_dist.frame_replay import batch_bytes
    from emcluster_dist.runtime.benchmarks import ColocationProbe, two_node_cluster
    from emcluster_dist.types import PolicyState

    if args.repeats < 1 or args.steps < 1:
        raise UsageError("--repeats and --steps: must be >= 1")
    cfg, task_set = load_config(args.config or "atari_smoke", args.set)
    if cfg.algorithm.kind != "iqn":
        raise UsageError(f"bench colocation: needs algorithm.kind iqn (a frame replay), got {cfg.algorithm.kind}")
    a = cfg.algorithm
    acting = make_algorithm(a, task_set, seed=0).acting_state()
    acting = PolicyState(acting.arrays, {"env_steps": a.min_replay + a.epsilon_decay_steps, "updates": 0})
    only_game_0 = np.array([0] + [1] * (len(task_set.names) - 1))
    batch_mb = batch_bytes(a.batch_size, task_set.observation_space) / 1e6
    batches = 200
    print(f"colocation benchmark ({cfg.name}): a frame replay actor filled with {args.steps:,} steps of "
          f"{task_set.names[0]}, batches of {a.batch_size} ({batch_mb:.2f} MB, prefetch {cfg.replay.prefetch}) "
          f"fetched by a learner-side client on the replay's node and on another node of a two-node local "
          f"cluster, {batches} batches per repeat, median of {args.repeats}", flush=True)
    got: dict[str, list[float]] = {"co-located": [], "other node": []}
    with two_node_cluster() as (near, far):
        probe = ColocationProbe(cfg, task_set, near, far)
        try:
            nodes = probe.nodes()
            if nodes["co-located"] != near or nodes["other node"] != far:
                raise RunError(f"bench colocation: the fetchers are not where they were put: {nodes}")
            print(f"  replay filled: {probe.fill(only_game_0, acting, args.steps):,} rows", flush=True)
            for repeat in range(args.repeats + 1):          # the first round warms up
                line = []
                for where in got:                           # both in each round, side by side
                    s = probe.fetch(where, batches, seed=repeat)
                    line.append(f"{where} {s * 1e3:.2f} ms")
                    if repeat:
                        got[where].append(s)
                print(f"  {'warm-up' if repeat == 0 else f'repeat {repeat}'}: " + "  ".join(line) + " per batch",
                      flush=True)
        finally:
            probe.close()
    near_s, far_s = (statistics.median(got[w]) for w in ("co-located", "other node"))
    print(f"seconds per batch: co-located {near_s * 1e3:.2f} ms ({batch_mb / near_s / 1e3:.2f} GB/s), other node "
          f"{far_s * 1e3:.2f} ms ({batch_mb / far_s / 1e3:.2f} GB/s); other node / co-located {far_s / near_s:.2f}")
    return 0
