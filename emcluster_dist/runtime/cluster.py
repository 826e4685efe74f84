"""Starting or joining Ray, and sizing the actors to the cluster."""
from __future__ import annotations

import logging
import math
import os
import socket

import ray

from emcluster_dist.config import RuntimeConfig
from emcluster_dist.types import RunError


class ClusterError(RunError):
    """Ray could not be reached, or the run does not fit the cluster (a configuration problem)."""

    exit_code = 2


def _reachable(address: str, timeout_s: float = 5.0) -> str | None:
    """None if a TCP connection to `address` ("host:port" or "ray://host:port") opens, else why not.

    Ray itself retries an unreachable GCS for minutes; this check fails in seconds.
    "auto" and other forms without a port are left to Ray.
    """
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        return None
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as e:
        return e.strerror or str(e) or type(e).__name__
    return None


def connect(rc: RuntimeConfig) -> None:
    """Start a local single-node Ray instance, or join the cluster at `rc.address`.

    A local instance is a real Ray (Ray 2.61 has no local_mode): separate
    worker processes, object store, scheduler. Token authentication stays at
    Ray's default; joining a cluster needs its token in RAY_AUTH_TOKEN or
    RAY_AUTH_TOKEN_PATH (docs/deploying.md).
    """
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    common = dict(logging_level=logging.WARNING, log_to_driver=True)
    if rc.address:
        why = _reachable(rc.address)
        if why:
            raise ClusterError(f"runtime.address: cannot reach a Ray cluster at {rc.address} ({why})")
    try:
        if rc.address:
            ray.init(address=rc.address, **common)
        else:
            ray.init(address="local", num_cpus=rc.num_cpus or os.cpu_count() or 1,
                     include_dashboard=rc.include_dashboard, dashboard_host="127.0.0.1", **common)
    except Exception as e:       # Ray raises a bare Exception when its node does not start in time
        first = str(e).splitlines()[0] if str(e).strip() else type(e).__name__
        if rc.address:
            raise ClusterError(f"runtime.address: could not join the cluster at {rc.address}: {first}") from None
        raise ClusterError(f"runtime: could not start a local Ray instance: {first}") from None


def shutdown() -> None:
    if ray.is_initialized():
        ray.shutdown()


def node_memory_bytes() -> int:
    """Physical memory of this machine."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def check_replay_memory(replay_bytes_per_policy: int, n_policies: int, local: bool,
                        available: int | None = None) -> None:
    """Refuse replay capacities this node cannot hold, with the figures.

    A local instance holds every policy's buffer; on a cluster each buffer must
    at least fit one node like this one. Buffers are preallocated lazily by the
    OS, so a run that does not fit would otherwise die only once they fill.
    """
    available = node_memory_bytes() if available is None else available
    need = replay_bytes_per_policy * (n_policies if local else 1)
    if need > 0.9 * available:
        what = f"{n_policies} replay buffers" if local else "one replay buffer"
        raise ClusterError(f"algorithm.buffer_capacity: {what} need {need / 2**30:.1f} GiB; "
                           f"this node has {available / 2**30:.1f} GiB")


def floor_share(cpus: float) -> float:
    """`cpus` rounded down to Ray's resource precision (1e-4), so that n shares of total / n never add
    up to more than the total (rounded up, the last actor of a full cluster would wait for room)."""
    return math.floor(cpus * 1e4) / 1e4


def plan_cpus(rc: RuntimeConfig, n_learners: int, n_replay: int = 0,
              n_collectors: int = 0) -> tuple[float, float, float]:
    """Logical CPUs per learner, per evaluator and per collector actor.

    Unset shares split the cluster's CPUs evenly over all actors (at most 1
    each; a replay actor gets a learner's share), so that the default run fits a 2-core machine; the actors still use
    whatever cores are free, since these are scheduling figures. Explicit
    shares that do not fit are refused with the figures.
    """
    total = float(ray.cluster_resources().get("CPU", 0.0))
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
