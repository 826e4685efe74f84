"""One placement plan: which actors a run has, what each asks Ray for, and where each goes.

    placement = plan(cfg, n_policies)          # sized to the connected cluster; refuses what cannot fit
    placement.slot("evaluator").options()      # num_cpus, num_gpus, scheduling strategy: what .options() takes
    placement.actors                           # how many actors the run holds

RayWorkers spawns exactly what the plan lists; `emcluster sweep` slices the cluster by the plan's
actor count; `emcluster bench` adds its own evaluators through RayWorkers' public methods, which
ask the same slots; the cost model (costmodel.py) counts evaluators and collectors from the same
runtime section. The layout today:

- per policy: a learner, a replay actor (replay-based algorithms with replay.actor), and
  runtime.collectors collector actors, spread over the nodes;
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
from emcluster_dist.config import Config, RuntimeConfig
from emcluster_dist.runtime.cluster import ClusterError

Role = Literal["learner", "replay", "collector", "evaluator"]


@dataclass(frozen=True)
class Slot:
    """What one actor of a role asks Ray for, and how it is placed: `spread` over as many nodes as
    possible (SPREAD), or Ray's default (packed onto the first node that fits)."""

    cpus: float
    gpus: float = 0.0
    spread: bool = False

    def options(self) -> dict:
        """The keyword arguments of an actor class's `.options()` for this slot."""
        extra = {"scheduling_strategy": "SPREAD"} if self.spread else {}
        return {"num_cpus": self.cpus, "num_gpus": self.gpus, **extra}

    def resources(self) -> dict[str, float]:
        return {"CPU": self.cpus, "GPU": self.gpus}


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


def layout(cfg: Config, n_policies: int, learner_cpus: float, evaluator_cpus: float,
           collector_cpus: float) -> Placement:
    """The plan with given CPU shares (a replay actor takes a learner's share, on no GPU)."""
    r = cfg.runtime
    return Placement(n_policies, r.evaluators, replay_actors(cfg), r.collectors, {
        "learner": Slot(learner_cpus, r.learner_gpus),
        "replay": Slot(learner_cpus),
        "collector": Slot(collector_cpus, r.collector_gpus, spread=True),
        "evaluator": Slot(evaluator_cpus, r.evaluator_gpus, spread=True),
    })


def plan(cfg: Config, n_policies: int) -> Placement:
    """The plan sized to the connected cluster, refusing CPU and GPU asks it cannot meet."""
    check_gpus(cfg.runtime, n_policies)
    bare = layout(cfg, n_policies, 0.0, 0.0, 0.0).counts
    return layout(cfg, n_policies, *plan_cpus(cfg.runtime, n_policies, bare["replay"], bare["collector"]))


def total_cpus() -> float:
    """The connected cluster's logical CPUs."""
    import ray

    return float(ray.cluster_resources().get("CPU", 0.0))


def floor_share(cpus: float) -> float:
    """`cpus` rounded down to Ray's resource precision (1e-4), so that n shares of total / n never add
    up to more than the total (rounded up, the last actor of a full cluster would wait for room)."""
    return math.floor(cpus * 1e4) / 1e4


def plan_cpus(rc: RuntimeConfig, n_learners: int, n_replay: int = 0,
              n_collectors: int = 0) -> tuple[float, float, float]:
    """Logical CPUs per learner, per evaluator and per collector actor: unset shares split the
    cluster's CPUs evenly over all actors (at most 1 each; a replay actor gets a learner's share);
    explicit shares that do not fit are refused with the figures."""
    total = total_cpus()
    n_actors = n_learners + rc.evaluators + n_replay + n_collectors
    even = min(1.0, floor_share(total / n_actors)) if total > 0 else 0.0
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


def check_gpus(rc: RuntimeConfig, n_learners: int) -> None:
    """Refuse learner, evaluator and collector GPU requests the cluster cannot meet, naming what is missing.

    Ray would otherwise leave the actors pending forever. An actor asking
    for whole GPUs needs them on one node.
    """
    import ray

    asks = [("learner_gpus", "learners", n_learners, rc.learner_gpus),
            ("evaluator_gpus", "evaluators", rc.evaluators, rc.evaluator_gpus),
            ("collector_gpus", "collectors", n_learners * rc.collectors, rc.collector_gpus)]
    asks = [a for a in asks if a[2] and a[3] > 0]
    if not asks:
        return
    total = float(ray.cluster_resources().get("GPU", 0.0))
    need = sum(n * gpus for _, _, n, gpus in asks)
    if need > total + 1e-9:
        what = " + ".join(f"{n} {name} x {gpus:g} GPU" for _, name, n, gpus in asks)
        raise ClusterError(f"runtime.{asks[0][0]}: {what} need {need:g} GPUs; the cluster has {total:g}")
    per_node = max((n["Resources"].get("GPU", 0.0) for n in ray.nodes() if n.get("Alive")), default=0.0)
    for key, name, _, gpus in asks:
        if gpus > per_node + 1e-9:
            raise ClusterError(f"runtime.{key}: one of the {name} asks for {gpus:g} GPUs; "
                               f"the largest node has {per_node:g}")
