"""`emcluster bench estep`: the config's E-step on Ray, batched with 1 and 2 evaluators and one
environment at a time with 2, measured side by side (alternating) on the same policies, next to the
batched E-step in-process."""

from __future__ import annotations

import statistics

import numpy as np

from emcluster_dist import config as config_mod
from emcluster_dist.em import build_strategy
from emcluster_dist.runner import load_config
from emcluster_dist.types import UsageError
from emcluster_dist.bench.common import timed


def estep(args) -> int:
    """The config's E-step on Ray: batched play (runtime.envs_per_actor) with 1 and 2 evaluators, one
    environment at a time with 2 evaluators, and batched in-process; alternating, on the same policies."""
    from emcluster_dist.runtime import cluster
    from emcluster_dist.runtime.inline import InlineWorkers
    from emcluster_dist.runtime.pool import ActorPool
    from emcluster_dist.runtime.ray_workers import RayWorkers
    from emcluster_dist.tasks import envs_per_actor

    if args.repeats < 1:
        raise UsageError("--repeats: must be >= 1")
    args.config = args.config or "corner_grid"
    # a benchmark keeps no run directory: nothing to resume, so no replay on disk (replay.persist)
    cfg, task_set = load_config(args.config, [*args.set, "runtime.evaluators=5", "replay.persist=false"])
    single = config_mod.load(args.config, [*args.set, "runtime.evaluators=5", "runtime.envs_per_actor=1",
                                           "replay.persist=false"])
    strategy = build_strategy(cfg.em, len(task_set.names), cfg.seed)
    n, pairs = strategy.n_policies, strategy.pairs()
    cluster.connect(cfg.runtime)
    try:
        workers = RayWorkers.start(cfg, n)
        try:
            trained = cfg.em.steps_per_m_step * n <= 50_000
            if trained:     # one M-step first, so that the policies are not all the same untrained one
                workers.train(0, np.arange(len(task_set.names)) % n)
            inline = InlineWorkers(cfg, n)
            inline.set_states(workers.get_states())
            # two of the five evaluators become one-environment-at-a-time evaluators, with the same CPU share
            workers.remove(workers.evaluators[3:])
            ones = workers.add_evaluators(single, 2, "one-env")
            pools = {"1": ActorPool(workers.evaluators[:1]), "2": ActorPool(workers.evaluators[1:3]),
                     "one-env": ActorPool(ones)}
            results = inline.evaluate(1, pairs)
            steps = sum(r.steps for r in results)
            b = envs_per_actor(cfg)
            print(f"E-step benchmark: {task_set.kind}, {len(task_set.names)} tasks, strategy {cfg.em.strategy}, "
                  f"{len(pairs)} pairs, {steps:,} evaluation steps, {b} environments per evaluator, "
                  f"{'policies after one M-step' if trained else 'untrained policies (the M-step is long)'}; "
                  f"median of {args.repeats} E-steps per setting, alternating")
            times: dict[str, list[float]] = {"inline": [], **{k: [] for k in pools}}
            for pool in pools.values():      # warm-up: envs built, code paths hot
                workers.pool = pool
                workers.evaluate(1, pairs)
            for _ in range(args.repeats):
                times["inline"].append(timed(lambda: inline.evaluate(1, pairs)))
                for key, pool in pools.items():
                    workers.pool = pool
                    times[key].append(timed(lambda: workers.evaluate(1, pairs)))
        finally:
            workers.close()
    finally:
        cluster.shutdown()
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"{'setting':<44} {'wall time':>10} {'eval steps/s':>13}")
    for key, label in (("inline", f"batched ({b} envs), in-process"), ("1", f"batched ({b} envs), 1 evaluator"),
                       ("2", f"batched ({b} envs), 2 evaluators"), ("one-env", "one env at a time, 2 evaluators")):
        print(f"{label:<44} {med[key] * 1e3:>8.1f}ms {steps / med[key]:>13,.0f}")
    print(f"one env at a time / batched, 2 evaluators: {med['one-env'] / med['2']:.2f}x the wall time   "
          f"1 / 2 evaluators (batched): {med['1'] / med['2']:.2f}")
    return 0
