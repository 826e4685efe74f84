"""Starting and stopping actors with deadlines.

Ray keeps an actor it cannot place pending forever, and a call on it waits as
long. So every actor this system creates is started through `wait_started`:
past `runtime.start_timeout_s` the run stops with one line naming the actors
still unplaced, what they asked for, and what the cluster has free. And
`kill_and_release` waits until the killed actors are dead and their resources
are back in Ray's view of the cluster, so that the next actors (the next
workload of a benchmark, the next run of a sweep) find them free.
"""
from __future__ import annotations

import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

import ray
from ray.exceptions import GetTimeoutError, RayActorError, RayError
from ray.util.placement_group import remove_placement_group

from emcluster_dist.runtime.cluster import describe_nodes, gib, node_sizes
from emcluster_dist.types import RunError

LOCAL_START_TIMEOUT_S = 300.0
CLUSTER_START_TIMEOUT_S = 1800.0       # an autoscaler may be adding nodes
RELEASE_TIMEOUT_S = 30.0


class ActorsNotPlaced(RunError):
    """Actors that Ray could not place (or start) within runtime.start_timeout_s."""


@dataclass(frozen=True)
class Ask:
    """An actor's role ("learner", "evaluator", ...), index and the resources it asked Ray for."""

    role: str
    index: str
    resources: dict[str, float] = field(default_factory=dict)
    grouped: bool = False          # placed in a placement group's bundle: its resources return to the group


def start_timeout_s(timeout_s: float | None, local: bool) -> float:
    """runtime.start_timeout_s, or its default: generous on a cluster, where nodes may still be coming."""
    if timeout_s is not None:
        return timeout_s
    return LOCAL_START_TIMEOUT_S if local else CLUSTER_START_TIMEOUT_S


def _figures(resources: dict[str, float]) -> str:
    parts = [f"{resources[k]:.3g} {k}" for k in ("CPU", "GPU") if resources.get(k)]
    if resources.get("memory"):
        parts.append(f"{gib(resources['memory'])} memory")
    parts += [f"{v:.3g} {k}" for k, v in sorted(resources.items()) if k not in ("CPU", "GPU", "memory") and v]
    return ", ".join(parts) or "no resources"


def _unplaced(asks: Iterable[Ask]) -> str:
    """'evaluator 0, 1 (0.5 CPU each); learner 2 (0.5 CPU, 0.25 GPU)': the asks grouped by role and size."""
    groups: dict[tuple[str, str], list[str]] = {}
    for ask in asks:
        groups.setdefault((ask.role, _figures(ask.resources)), []).append(ask.index)
    return "; ".join(f"{role} {', '.join(idx)} ({size}{' each' if len(idx) > 1 else ''})"
                     for (role, size), idx in groups.items())


def _cluster_figures(asks: Iterable[Ask] = ()) -> str:
    """The cluster's total and free CPUs and GPUs; where an ask wants memory, its memory and node sizes too."""
    total, free = ray.cluster_resources(), ray.available_resources()
    keys = [k for k in ("CPU", "GPU") if total.get(k)] or ["CPU"]
    text = ", ".join(f"{total.get(k, 0.0):.3g} {k} ({free.get(k, 0.0):.3g} free now)" for k in keys)
    if any(ask.resources.get("memory") for ask in asks):
        text += (f", {gib(total.get('memory', 0.0))} memory ({gib(free.get('memory', 0.0))} free now); "
                 f"{describe_nodes(node_sizes())}")
    return text


def wait_started(actors: list[tuple[Ask, Any]], timeout_s: float,
                 progress: Callable[[str], None] | None = None, progress_after_s: float = 15.0) -> None:
    """Wait until every actor's constructor has run.

    Raises the RayError of an actor whose constructor raised, as soon as it
    does; ActorsNotPlaced, naming the actors still waiting and the cluster's
    figures, once `timeout_s` has passed. `progress` gets one line if the wait
    lasts longer than `progress_after_s` (and one every minute after that).
    """
    if not actors:
        return
    pending = {handle.__ray_ready__.remote(): ask for ask, handle in actors}
    start = time.monotonic()
    next_note = start + progress_after_s
    while pending:
        now = time.monotonic()
        left = start + timeout_s - now
        if left <= 0:
            raise ActorsNotPlaced(
                f"runtime.start_timeout_s: {len(pending)} of {len(actors)} actors not started after "
                f"{timeout_s:g} s: {_unplaced(pending.values())}; the cluster has {_cluster_figures(pending.values())}. "
                "Free the resources (other jobs' actors, a previous run still stopping), add nodes, or ask "
                "for less (runtime.*_cpus, runtime.*_gpus, algorithm.buffer_capacity)") from None
        ready, _ = ray.wait(list(pending), num_returns=1, timeout=min(left, max(0.1, next_note - now)))
        for ref in ready:
            pending.pop(ref)
            ray.get(ref)                       # a constructor that raised raises here
        if pending and progress is not None and time.monotonic() >= next_note:
            progress(f"waiting for Ray to place {len(pending)} of {len(actors)} actors "
                     f"({time.monotonic() - start:.0f} s of runtime.start_timeout_s={timeout_s:g}): "
                     f"{_unplaced(pending.values())}; the cluster has {_cluster_figures(pending.values())}")
            next_note = time.monotonic() + 60.0


def kill(handle) -> None:
    try:
        ray.kill(handle, no_restart=True)
    except Exception:  # already gone  # noqa: BLE001
        pass


def _kill_all(actors: list[tuple[Ask, Any]], groups: list[tuple[Any, dict[str, float]]]) -> None:
    for _, handle in actors:
        kill(handle)
    for group, _ in groups:
        try:
            remove_placement_group(group)
        except Exception:  # already removed  # noqa: BLE001
            pass


def kill_and_release(actors: list[tuple[Ask, Any]], timeout_s: float = RELEASE_TIMEOUT_S,
                     groups: list[tuple[Any, dict[str, float]]] = ()) -> None:
    """Kill the actors, remove the placement `groups` (each with the resources of its bundles) and
    wait, at most `timeout_s`, until Ray reports the actors dead and the resources the placed ones
    and the groups held free again.

    Ray marks a killed actor dead at once, but its resources return to the
    cluster's view a moment later; actors asked for in between would wait for
    them. Other jobs taking resources meanwhile can keep the free figure from
    rising: the wait then ends at `timeout_s`, never later.
    """
    if not actors and not groups:
        return
    if timeout_s <= 0:                          # nothing waits for the resources: kill and go
        _kill_all(actors, groups)
        return
    # Which actors hold resources: those placed and idle answer at once (a busy one's resources are
    # not waited for; an unplaced one holds none). An actor in a group holds the group's.
    probes = {handle.__ray_ready__.remote(): ask for ask, handle in actors}
    answered, _ = ray.wait(list(probes), num_returns=len(probes), timeout=1.0)
    held: Counter[str] = Counter()
    for ref in answered:
        try:
            ray.get(ref)
        except RayError:
            continue
        if not probes[ref].grouped:
            held.update({k: v for k, v in probes[ref].resources.items() if v})
    for group, resources in groups:
        if group.wait(timeout_seconds=0):
            held.update({k: v for k, v in resources.items() if v})
    free_before, total = ray.available_resources(), ray.cluster_resources()
    _kill_all(actors, groups)
    deadline = time.monotonic() + timeout_s
    for _, handle in actors:
        try:
            ray.get(handle.__ray_ready__.remote(), timeout=max(0.0, deadline - time.monotonic()))
        except RayActorError:
            continue                           # dead, as asked
        except (GetTimeoutError, RayError):
            break
    # Ray keeps resource amounts to 1e-4: allow that much per actor.
    slack = 1e-3 * (len(actors) + len(groups))
    want = {k: min(total.get(k, 0.0), free_before.get(k, 0.0) + v) - slack for k, v in held.items()}
    while time.monotonic() < deadline:
        free = ray.available_resources()
        if all(free.get(k, 0.0) >= v for k, v in want.items()):
            return
        time.sleep(0.05)


def stderr_progress(stream=None) -> Callable[[str], None]:
    return lambda line: print(line, file=stream or sys.stderr, flush=True)
