"""One placement plan: which actors a run has, what each asks Ray for, and where each goes.

    placement = plan(cfg, n_policies)          # sized to the connected cluster; refuses what cannot fit
    placement.slot("evaluator").options()      # num_cpus, num_gpus, memory, strategy: what .options() takes
    placement.group_bundles()                  # a policy's placement group: its learner and its replay
    placement.actors                           # how many actors the run holds

RayWorkers spawns exactly what the plan lists; `emcluster sweep` slices the cluster by the plan's
actor count; `emcluster bench` adds its own evaluators through RayWorkers' public methods, which
ask the same slots; the cost model (costmodel.py) counts evaluators and collectors from the same
runtime section, and `emcluster bench plan` prints its memory per node. The layout:

- per policy: a learner, a replay actor (replay-based algorithms with replay.actor), and
  runtime.collectors collector actors spread over the nodes. A learner and its replay actor share
  a node: they are the two bundles of one STRICT_PACK placement group per policy, so the update
  batches the learner pulls never cross the network. Ray re-places a group whose node is lost
  (both bundles together, on a node that fits both); the replacements go into the same bundles.
- the replay actor asks Ray for the memory its config implies (`replay.ReplaySpec.nbytes`:
  capacity x row bytes x rings it can fill, docs/deploying.md), so Ray puts it where that fits;
  with `replay.actor: false` the learner, which then holds the replay, asks for it.
  A local instance refuses a group that fits no node at once; on a cluster (nodes may still be
  coming) runtime.start_timeout_s reports it, naming the node sizes.
- runtime.evaluators evaluator actors, spread over the nodes;
- unset CPU shares split the cluster's CPUs evenly over all actors (at most 1 each; a replay actor
  takes a learner's share), so the default run fits a 2-core machine; the actors still use whatever
  cores are free, since these are scheduling figures. Explicit shares that do not fit are refused
  with the figures, as are GPU asks the cluster cannot meet.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from emcluster_dist.algorithms import algorithm_class
from emcluster_dist.config import Config, ConfigError, RuntimeConfig
from emcluster_dist.config.sections import MIN_CPU_SHARE as _MIN_CPU_SHARE
from emcluster_dist.runtime.cluster import ClusterError, describe_nodes, gib, node_sizes, size_text

Role = Literal["learner", "replay", "collector", "evaluator"]


@dataclass(frozen=True)
class Slot:
    """What one actor of a role asks Ray for (`memory` in bytes), and how it is placed: `spread` over
    as many nodes as possible (SPREAD), in bundle `bundle` of its policy's placement group, or Ray's
    default (packed onto the first node that fits)."""

    cpus: float
    gpus: float = 0.0
    spread: bool = False
    memory: int = 0
    bundle: int | None = None

    def options(self, group=None) -> dict:
        """The keyword arguments of an actor class's `.options()` for this slot (`group`: the policy's
        placement group, for a slot with a bundle)."""
        extra: dict = {"memory": self.memory} if self.memory else {}
        if self.spread:
            extra["scheduling_strategy"] = "SPREAD"
        if group is not None:
            from ray.util.scheduling_strategies import PlacementGroupSchedulingStrategy

            extra["scheduling_strategy"] = PlacementGroupSchedulingStrategy(
                placement_group=group, placement_group_bundle_index=self.bundle)
        return {"num_cpus": self.cpus, "num_gpus": self.gpus, **extra}

    def resources(self) -> dict[str, float]:
        """What the slot takes from Ray's resources (zero amounts left out: Ray refuses them in bundles)."""
        wanted = {"CPU": self.cpus, "GPU": self.gpus, "memory": float(self.memory)}
        return {k: v for k, v in wanted.items() if v}


@dataclass(frozen=True)
class Placement:
    """The run's actors: per policy a learner, a replay actor where `replays`, and
    `collectors_per_policy` collectors; `evaluators` evaluators; and each role's slot."""

    n_policies: int
    evaluators: int
    replays: bool
    collectors_per_policy: int
    slots: dict[str, Slot]

    def slot(self, role: Role) -> Slot:
        return self.slots[role]

    @property
    def grouped(self) -> bool:
        """Whether each policy's learner and replay actor go into a placement group of their own."""
        return self.replays

    def group_bundles(self) -> list[dict[str, float]]:
        """One policy's placement group: a bundle per slot that has one, in bundle order."""
        slots = sorted((s for s in self.slots.values() if s.bundle is not None), key=lambda s: s.bundle)
        return [s.resources() or {"CPU": 1e-4} for s in slots]

    def group_needs(self) -> dict[str, float]:
        """What one policy's group needs on one node."""
        need: dict[str, float] = {}
        for bundle in self.group_bundles():
            for k, v in bundle.items():
                need[k] = need.get(k, 0.0) + v
        return need

    @property
    def counts(self) -> dict[str, int]:
        """Actors per role."""
        return {"learner": self.n_policies, "replay": self.n_policies if self.replays else 0,
                "collector": self.n_policies * self.collectors_per_policy, "evaluator": self.evaluators}

    @property
    def actors(self) -> int:
        return sum(self.counts.values())

    def describe(self) -> str:
        """'4 learners, 2 evaluators, 4 collectors': what a run's start line says."""
        c = self.counts
        extra = f", {c['collector']} collectors" if c["collector"] else ""
        return f"{c['learner']} learners, {c['evaluator']} evaluators{extra}"


def replay_actors(cfg: Config) -> bool:
    """Whether each policy gets a replay actor: replay-based algorithms with `replay.actor`."""
    return algorithm_class(cfg.algorithm.kind).uses_replay and cfg.replay.actor


def actor_count(cfg: Config, n_policies: int) -> int:
    """How many actors a run of `cfg` with `n_policies` holds (before it is sized to a cluster)."""
    return layout(cfg, n_policies, 0.0, 0.0, 0.0).actors


def replay_bytes(cfg: Config, task_set=None) -> int:
    """The memory one policy's replay takes, and its holder asks Ray for: its ReplaySpec's (0 for an
    algorithm without replay) for `task_set` (default: the config's, built here). The replay actor
    holds it, or with `replay.actor: false` the learner."""
    if not algorithm_class(cfg.algorithm.kind).uses_replay:
        return 0
    from emcluster_dist.learner import replay_spec
    from emcluster_dist.tasks import make_task_set

    return int(replay_spec(cfg, task_set or make_task_set(cfg.tasks)).nbytes)


def layout(cfg: Config, n_policies: int, learner_cpus: float, evaluator_cpus: float,
           collector_cpus: float, replay_memory: int = 0) -> Placement:
    """The plan with given CPU shares (a replay actor takes a learner's share, on no GPU) and replay
    memory (bytes per replay actor). With replay actors, a policy's learner and replay are bundles
    0 and 1 of its placement group."""
    r = cfg.runtime
    grouped = replay_actors(cfg)
    return Placement(n_policies, r.evaluators, grouped, r.collectors, {
        # a learner that holds its replay itself (replay.actor: false) asks for the replay's memory
        "learner": Slot(learner_cpus, r.learner_gpus, memory=0 if grouped else replay_memory,
                        bundle=0 if grouped else None),
        "replay": Slot(learner_cpus, memory=replay_memory, bundle=1 if grouped else None),
        "collector": Slot(collector_cpus, r.collector_gpus, spread=True),
        "evaluator": Slot(evaluator_cpus, r.evaluator_gpus, spread=True),
    })


def plan(cfg: Config, n_policies: int, nodes: list[dict[str, float]] | None = None, task_set=None) -> Placement:
    """The plan sized to the cluster's alive `nodes` (each its CPU, GPU and memory, as
    cluster.node_sizes gives them; by default the connected cluster's), refusing CPU and GPU asks
    they cannot meet (and, on a local instance, a policy's group that fits no node). `task_set`: the
    config's, where already built (the replay's size is read from it)."""
    nodes = node_sizes() if nodes is None else nodes
    check_gpus(cfg.runtime, n_policies, nodes)
    bare = layout(cfg, n_policies, 0.0, 0.0, 0.0).counts
    shares = plan_cpus(cfg.runtime, n_policies, bare["replay"], bare["collector"],
                       total=sum(n.get("CPU", 0.0) for n in nodes))
    placement = layout(cfg, n_policies, *shares, replay_memory=replay_bytes(cfg, task_set))
    if cfg.runtime.address is None:
        check_group_fits(placement, nodes)
    return placement


def group_misfit(placement: Placement, nodes: list[dict[str, float]]) -> str | None:
    """Why no node can hold one policy's learner and replay together (or a learner holding its
    replay), or None when one can."""
    if placement.grouped:
        need, what = placement.group_needs(), "a policy's learner and replay actor share a node and need"
        memory = placement.slot("replay").memory
    else:
        need, what = placement.slot("learner").resources(), "a learner holding its replay needs"
        memory = placement.slot("learner").memory
        if not memory:
            return None
    if any(all(node.get(k, 0.0) + 1e-6 >= v for k, v in need.items()) for node in nodes):
        return None
    return f"{what} {size_text(need)} there (its replay {gib(memory)}); no node has that ({describe_nodes(nodes)})"


def check_group_fits(placement: Placement, nodes: list[dict[str, float]]) -> None:
    why = group_misfit(placement, nodes)
    if why is not None:
        raise ClusterError(f"algorithm.buffer_capacity: {why}; lower it, or give Ray more memory "
                           "(runtime.memory_gib on a local instance, larger nodes on a cluster)")


def total_cpus() -> float:
    """The connected cluster's logical CPUs."""
    import ray

    return float(ray.cluster_resources().get("CPU", 0.0))


def floor_share(cpus: float) -> float:
    """`cpus` rounded down to Ray's resource precision (1e-4), so that n shares of total / n never add
    up to more than the total (rounded up, the last actor of a full cluster would wait for room)."""
    return math.floor(cpus * 1e4) / 1e4


# The smallest CPU share an actor may get (config.sections; a given share below it is refused at load)
MIN_CPU_SHARE = _MIN_CPU_SHARE


def plan_cpus(rc: RuntimeConfig, n_learners: int, n_replay: int = 0, n_collectors: int = 0,
              total: float | None = None) -> tuple[float, float, float]:
    """Logical CPUs per learner, per evaluator and per collector actor: unset shares split the
    cluster's `total` CPUs (by default the connected cluster's) evenly over all actors (at most 1 each; a replay actor gets a learner's share);
    explicit shares that do not fit are refused with the figures, and so is an even split below
    MIN_CPU_SHARE."""
    total = total_cpus() if total is None else total
    n_actors = n_learners + rc.evaluators + n_replay + n_collectors
    even = min(1.0, floor_share(total / n_actors)) if total > 0 else 0.0
    unset = [rc.learner_cpus, rc.evaluator_cpus, rc.collector_cpus]
    if total > 0 and None in unset and even < MIN_CPU_SHARE:
        raise ConfigError(f"runtime: {n_actors:,} actors ({n_learners:,} learners, {rc.evaluators} evaluators, "
                          f"{n_replay:,} replay actors, {n_collectors:,} collectors) on {total:g} CPUs would get "
                          f"{total / n_actors:.4g} CPU each, below {MIN_CPU_SHARE:g}: fewer policies, evaluators or "
                          "collectors, or more CPUs")
    given = {k: v for k, v in (("learner_cpus", rc.learner_cpus), ("evaluator_cpus", rc.evaluator_cpus),
                               ("collector_cpus", rc.collector_cpus)) if v is not None and v < MIN_CPU_SHARE}
    if given:       # a config's own is refused at load; a sweep's slice of the cluster gets here
        key, share = next(iter(given.items()))
        raise ConfigError(f"runtime.{key}: {share:.4g} CPU per actor, below {MIN_CPU_SHARE:g}: fewer runs at a time, "
                          "policies, evaluators or collectors, or more CPUs")
    learner = rc.learner_cpus if rc.learner_cpus is not None else even
    evaluator = rc.evaluator_cpus if rc.evaluator_cpus is not None else even
    collector = rc.collector_cpus if rc.collector_cpus is not None else even
    need = (n_learners + n_replay) * learner + rc.evaluators * evaluator + n_collectors * collector
    if total <= 0 or need > total + 1e-9:
        replay = f" + {n_replay} replay actors x {learner:g} CPU" if n_replay else ""
        collectors = f" + {n_collectors} collectors x {collector:g} CPU" if n_collectors else ""
        raise ClusterError(
            f"runtime: {n_learners} learners x {learner:g} CPU{replay} + {rc.evaluators} evaluators x "
            f"{evaluator:g} CPU{collectors} need {need:g} CPUs; the cluster has {total:g}")
    return learner, evaluator, collector


def check_gpus(rc: RuntimeConfig, n_learners: int, nodes: list[dict[str, float]] | None = None) -> None:
    """Refuse learner, evaluator and collector GPU requests the cluster's alive `nodes` (by default
    the connected cluster's) cannot meet, naming what is missing.

    Ray would otherwise leave the actors pending forever. An actor asking
    for whole GPUs needs them on one node.
    """
    asks = [("learner_gpus", "learners", n_learners, rc.learner_gpus),
            ("evaluator_gpus", "evaluators", rc.evaluators, rc.evaluator_gpus),
            ("collector_gpus", "collectors", n_learners * rc.collectors, rc.collector_gpus)]
    asks = [a for a in asks if a[2] and a[3] > 0]
    if not asks:
        return
    nodes = node_sizes() if nodes is None else nodes
    total = sum(n.get("GPU", 0.0) for n in nodes)
    need = sum(n * gpus for _, _, n, gpus in asks)
    if need > total + 1e-9:
        what = " + ".join(f"{n} {name} x {gpus:g} GPU" for _, name, n, gpus in asks)
        raise ClusterError(f"runtime.{asks[0][0]}: {what} need {need:g} GPUs; the cluster has {total:g}")
    per_node = max((n.get("GPU", 0.0) for n in nodes), default=0.0)
    for key, name, _, gpus in asks:
        if gpus > per_node + 1e-9:
            raise ClusterError(f"runtime.{key}: one of the {name} asks for {gpus:g} GPUs; "
                               f"the largest node has {per_node:g}")


def place_groups(placement: Placement, nodes: list[dict[str, float]]) -> tuple[list[int | None], list[dict[str, float]]]:
    """Where each policy's group (its learner and replay actor, or a learner holding its replay) can
    land on `nodes`, first fit in node order on what the groups before it left: a group only goes
    where all it asks for (CPU, GPU, memory) is free. (node index or None for each policy, what is
    left on each node). Ray may choose other nodes among those with room; the limits are these."""
    left = [dict(n) for n in nodes]
    need = placement.group_needs() if placement.grouped else placement.slot("learner").resources()
    need = {k: v for k, v in need.items() if v > 0}
    out: list[int | None] = []
    for _ in range(placement.n_policies):
        at = next((i for i, n in enumerate(left) if all(n.get(k, 0.0) + 1e-6 >= v for k, v in need.items())), None)
        if at is not None:
            for k, v in need.items():
                left[at][k] = left[at].get(k, 0.0) - v
        out.append(at)
    return out, left

