"""A pool of actors on `ray.wait`: our own, because ray.util.ActorPool handles no failures.

Each item is submitted to the least-loaded live actor (at most `max_in_flight`
per actor, so a slow actor does not hoard work). An item whose actor dies is
put back and runs on another actor; results come back in item order.
"""
from __future__ import annotations

from collections import deque
from typing import Any, Callable, Sequence

import ray
from ray.exceptions import RayActorError

from emcluster_dist.types import RunError


class NoLiveActors(RunError):
    """Every actor of the pool has died."""


class ActorPool:
    def __init__(self, actors: Sequence[Any], max_in_flight: int = 2):
        self.actors = list(actors)
        self.alive = [True] * len(self.actors)
        self.max_in_flight = max_in_flight
        self.failures = 0

    def map(self, submit: Callable[[Any, Any], ray.ObjectRef], items: Sequence[Any]) -> list[Any]:
        """`[ray.get(submit(actor, item)) for item in items]`, spread over the actors."""
        results: list[Any] = [None] * len(items)
        pending = deque(range(len(items)))
        in_flight: dict[ray.ObjectRef, tuple[int, int]] = {}
        load = [0] * len(self.actors)
        while pending or in_flight:
            while pending:
                free = [a for a in range(len(self.actors)) if self.alive[a] and load[a] < self.max_in_flight]
                if not free:
                    break
                actor = min(free, key=lambda a: load[a])
                item = pending.popleft()
                in_flight[submit(self.actors[actor], items[item])] = (actor, item)
                load[actor] += 1
            if not in_flight:
                raise NoLiveActors(f"all {len(self.actors)} actors of the pool have died")
            ready, _ = ray.wait(list(in_flight), num_returns=1)
            for ref in ready:
                actor, item = in_flight.pop(ref)
                load[actor] -= 1
                try:
                    results[item] = ray.get(ref)
                except RayActorError:
                    self.alive[actor] = False
                    self.failures += 1
                    pending.appendleft(item)
        return results
