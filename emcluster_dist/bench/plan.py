"""`emcluster bench plan`: the cost model (costmodel.py) of a config's iterations from the rates
`bench atari --rates` wrote; with --cluster, where the config's policy groups land on the nodes a
RayCluster manifest (KubeRay) describes, and what to change where they do not fit."""

from __future__ import annotations

import re
from pathlib import Path

from emcluster_dist.em import policies_of
from emcluster_dist.runner import load_config
from emcluster_dist.types import UsageError


# Ray's `memory` resource on a node is what is left of its memory once the object store takes its
# share: 30% by default (ray start's object_store_memory), so a pod's limit counts 70% here
RAY_MEMORY_SHARE = 0.7
_UNITS = {"": 1, "k": 1e3, "M": 1e6, "G": 1e9, "T": 1e12, "Ki": 2**10, "Mi": 2**20, "Gi": 2**30, "Ti": 2**40, "m": 1e-3}


def quantity(text) -> float:
    """A Kubernetes quantity ("16", "500m", "64Gi") as a number."""
    got = re.fullmatch(r"\s*([0-9.]+)\s*([A-Za-z]*)\s*", str(text))
    if not got or got.group(2) not in _UNITS:
        raise UsageError(f"bench plan --cluster: {text!r} is not a Kubernetes quantity")
    return float(got.group(1)) * _UNITS[got.group(2)]


def cluster_nodes(path: str) -> list[tuple[str, dict[str, float]]]:
    """(name, {CPU, GPU, memory}) of every Ray node a RayCluster manifest (or a RayJob's
    rayClusterSpec) starts: the head and each worker group's `replicas`, CPUs and GPUs from
    rayStartParams (or the container's limits), memory RAY_MEMORY_SHARE of the container's limit."""
    import yaml

    try:
        docs = [d for d in yaml.safe_load_all(Path(path).read_text()) if isinstance(d, dict)]
    except (OSError, yaml.YAMLError) as e:
        raise UsageError(f"bench plan --cluster {path}: {str(e).splitlines()[0]}") from None
    spec = next((d["spec"].get("rayClusterSpec", d["spec"]) for d in docs
                 if d.get("kind") in ("RayCluster", "RayJob") and isinstance(d.get("spec"), dict)
                 and ("headGroupSpec" in d["spec"] or "rayClusterSpec" in d["spec"])), None)
    if spec is None:
        raise UsageError(f"bench plan --cluster {path}: no RayCluster (or RayJob rayClusterSpec) in it")

    def node(group: dict) -> dict[str, float]:
        params = group.get("rayStartParams") or {}
        container = group["template"]["spec"]["containers"][0]
        limits = (container.get("resources") or {}).get("limits") or {}
        cpu = params.get("num-cpus", limits.get("cpu", 0))
        gpu = params.get("num-gpus", limits.get("nvidia.com/gpu", 0))
        return {"CPU": quantity(cpu), "GPU": quantity(gpu),
                "memory": RAY_MEMORY_SHARE * quantity(limits.get("memory", 0))}

    nodes = [("head", node(spec["headGroupSpec"]))]
    for group in spec.get("workerGroupSpecs") or []:
        size = node(group)
        nodes += [(f"{group['groupName']}-{i}", dict(size)) for i in range(int(group.get("replicas", 1)))]
    return nodes


def on_cluster(cfg, task_set, path: str, named: list[tuple[str, dict[str, float]]] | None = None) -> int:
    """Where `cfg`'s policy groups land on the nodes of the manifest at `path` (`named`: its nodes,
    where already read), and what to change where some fit no node."""
    from emcluster_dist.runtime.cluster import ClusterError, size_text
    from emcluster_dist.runtime.placement import place_groups, plan as place

    named = cluster_nodes(path) if named is None else named
    names, nodes = [n for n, _ in named], [size for _, size in named]
    n = policies_of(cfg.em, len(task_set.names))
    try:
        placement = place(cfg, n, nodes, task_set)
    except (ClusterError, ValueError) as e:
        print(f"{cfg.name} on {path}: {e}")
        return 1
    need = placement.group_needs() if placement.grouped else placement.slot("learner").resources()
    where, left = place_groups(placement, nodes)
    print(f"{cfg.name} on {path}: {len(nodes)} Ray nodes (memory: {RAY_MEMORY_SHARE:.0%} of each pod's limit, "
          f"the rest its object store)")
    for name, size in named:
        print(f"  {name:<16} {size_text(size)}")
    print(f"each of the {n} policy groups (a learner{' and its replay actor' if placement.grouped else ''}) asks "
          f"for {size_text(need)}")
    for i, name in enumerate(names):
        held = [p for p, at in enumerate(where) if at == i]
        if held:
            used = nodes[i]["memory"] - left[i]["memory"]
            print(f"  {name:<16} polic{'ies' if len(held) > 1 else 'y'} {', '.join(map(str, held))}: {used / 2**30:.1f} of "
                  f"{nodes[i]['memory'] / 2**30:.1f} GiB of memory, {nodes[i]['GPU'] - left[i]['GPU']:g} of "
                  f"{nodes[i]['GPU']:g} GPU")
    homeless = [p for p, at in enumerate(where) if at is None]
    if not homeless:
        print(f"every policy group has a node: the plan fits {path}")
        return 0
    fits = [i for i, size in enumerate(nodes) if all(size.get(k, 0.0) + 1e-6 >= v for k, v in need.items())]
    kinds = sorted({names[i].rsplit("-", 1)[0] for i in fits})
    per = max((min(int(nodes[i].get(k, 0.0) // v) for k, v in need.items() if v > 0) for i in fits), default=0)
    more = -(-len(homeless) // per) if per else None
    hint = (f"{more} more node{'s' if more != 1 else ''} of {' or '.join(kinds)} (each holds {per}): raise its "
            "replicas" if more else "no node of the manifest can hold one: a larger node, or a smaller replay")
    which = f"policies {', '.join(map(str, homeless))} fit" if len(homeless) > 1 else f"policy {homeless[0]} fits"
    print(f"{which} no node left: Ray would wait for room that never comes "
          f"(the autoscaler is what adds nodes). Change: {hint}")
    return 1


def plan(args) -> int:
    """The cost model (costmodel.py) of a config's iterations from the rates `bench atari --rates` wrote;
    with --cluster, where its policy groups land on a RayCluster manifest's nodes."""
    from emcluster_dist.costmodel import Layout, Rates, footprint, predict

    if args.nodes < 1:
        raise UsageError(f"bench plan: --nodes {args.nodes}: at least 1")
    if args.cluster:
        named = cluster_nodes(args.cluster)      # a manifest that cannot be read is refused first
        cfg, task_set = load_config(args.config or "atari12", args.set)
        return on_cluster(cfg, task_set, args.cluster, named)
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
