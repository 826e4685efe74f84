"""`emcluster bench plan`: the cost model (costmodel.py) of a config's iterations from the rates
`bench atari --rates` wrote."""

from __future__ import annotations

from emcluster_dist.em import policies_of
from emcluster_dist.runner import load_config
from emcluster_dist.types import UsageError


def plan(args) -> int:
    """The cost model (costmodel.py) of a config's iterations from the rates `bench atari --rates` wrote."""
    from emcluster_dist.costmodel import Layout, Rates, footprint, predict

    if args.nodes < 1:
        raise UsageError(f"bench plan: --nodes {args.nodes}: at least 1")
    if not args.rates:
        raise UsageError("bench plan: --rates FILE is needed (written by emcluster bench atari --rates FILE)")
    try:
        rates = Rates.load(args.rates)
    except (OSError, ValueError, TypeError) as e:
        raise UsageError(f"bench plan: --rates {args.rates}: {e}") from None
    cfg, task_set = load_config(args.config or "atari12", args.set)
    if cfg.em.eval_steps is None or cfg.algorithm.kind != "iqn":
        raise UsageError("bench plan: covers iqn configs with a step-budget E-step (em.eval_steps)")
    r = cfg.runtime
    cpus = args.cpus if args.cpus is not None else r.num_cpus
    if not cpus:
        raise UsageError("bench plan: --cpus N (the cluster's CPUs) is needed when runtime.num_cpus is not set")
    gpu = r.learner_gpus > 0
    if gpu and rates.cuda_updates_per_s is None and args.updates_per_s is None:
        raise UsageError("bench plan: the learners are on GPUs (runtime.learner_gpus) but the rates hold no CUDA "
                         "updates/s; give --updates-per-s")
    ups = args.updates_per_s or (rates.cuda_updates_per_s if gpu else rates.updates_per_s)
    n = policies_of(cfg.em, len(task_set.names))
    got = predict(cfg, rates, Layout.of(cfg, n, cpus, ups, args.episode_steps))
    print(f"cost model of {cfg.name}: {cfg.em.n_policies} policies, {cpus:g} CPUs, {r.evaluators} evaluators, "
          f"{r.collectors} collectors per policy, {ups:g} updates/s per learner; rates from {args.rates} "
          f"({rates.config}: evaluator {rates.eval_steps_per_s:.0f}, collector {rates.collect_steps_per_s:.0f} "
          f"agent steps/s)")
    print(f"E-step: {got.eval_steps:,} greedy steps, {got.e_step_s:.1f} s (bound by {got.e_bound}); M-steps: "
          f"{got.played:,} env steps per policy (episodes of {args.episode_steps or 'the cap'})")
    for i, (m, u, bound) in enumerate(zip(got.m_step_s, got.updates, got.m_bound)):
        if i < 3 or i == len(got.m_step_s) - 1:
            print(f"M-step of iteration {i}: {m:.1f} s, {u:,} updates (bound by {bound})")
    for schedule in ("sync", "overlap"):
        loop = got.loop_s(schedule)
        per = loop / len(got.m_step_s)
        last = got.iteration_s(len(got.m_step_s) - 1, schedule)
        print(f"predicted loop, em.schedule {schedule}: {loop:.1f} s for {len(got.m_step_s)} iterations ("
              + (f"{per / 3600:.2f} h" if per >= 3600 else f"{per:.1f} s") + f" per iteration; the last "
              f"{last:.1f} s)")
    fp = footprint(cfg, args.nodes, got)
    print(f"memory: each replay actor asks Ray for {fp.replay_bytes / 2**30:.1f} GiB; {n} policy groups (a learner "
          f"beside its replay) spread over {args.nodes} node{'s' if args.nodes > 1 else ''}: {fp.groups_per_node} "
          f"per node, {fp.memory_per_node / 2**30:.1f} GiB of replay per node (Ray puts more on a node only "
          "where its memory holds them)")
    apart = (f"; {fp.batch_bytes_apart / 1e9:.0f} GB if every replay were on another node than its learner"
             if args.nodes > 1 else "")
    print(f"replay batches: {fp.batch_bytes / 1e6:.2f} MB each, {fp.batches:,} in the last M-step: none across "
          f"nodes (each beside its learner){apart}")
    return 0
