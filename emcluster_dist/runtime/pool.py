"""A pool of actors on `ray.wait`: our own, because ray.util.ActorPool handles no failures.

Each item is submitted to the least-loaded live actor (at most `max_in_flight`
per actor, so a slow actor does not hoard work). An actor that dies, or that
runs an item longer than `timeout_s` (hung; counted from when the item starts
running, not from its submission), is killed and replaced by a new
one from `make_actor` (which Ray places on whatever nodes are left); all its
unfinished items go back in the queue and run again, so the results equal a
run without the failure. Each such failure is charged to the run's failure
budget. Results come back in item order.
"""
from __future__ import annotations

import time
from collections import deque
from typing import Any, Callable, Sequence

import ray
from ray.exceptions import RayActorError, RayError

from emcluster_dist.runtime.actors import ActorsNotPlaced, kill
from emcluster_dist.runtime.faults import FailureBudget
from emcluster_dist.types import RunError


class NoLiveActors(RunError):
    """Every actor of the pool has died and none can be replaced."""


class PoolClosed(RunError):
    """The pool's owner closed it (killed its actors) while it had work: no actor is replaced."""


class ActorPool:
    def __init__(self, actors: Sequence[Any], max_in_flight: int = 2, make_actor: Callable[[], Any] | None = None,
                 budget: FailureBudget | None = None, timeout_s: float | None = None, name: str = "actor",
                 start: Callable[[Any], None] | None = None, closed: Callable[[], bool] = lambda: False):
        self.actors = list(actors)
        # whether the owner has killed the actors (RayWorkers.close): a death then is not mended
        self.closed = closed
        # waits until a replacement has started, raising past its deadline (RayWorkers: runtime.start_timeout_s)
        self.start = start or (lambda actor: ray.get(actor.__ray_ready__.remote(), timeout=300))
        self.alive = [True] * len(self.actors)
        self.max_in_flight = max_in_flight
        self.make_actor = make_actor
        self.budget = budget or FailureBudget(limit=1 << 30)
        self.timeout_s = timeout_s
        self.name = name
        self.failures = 0

    def _fail(self, actor: int, what: str) -> None:
        self.failures += 1
        self.budget.spend(f"{self.name} {actor} {what}", self.name)
        kill(self.actors[actor])
        # Charged all the same (a death then may be its owner's kill or another's: it is not told
        # apart, and every death is counted once), but once the owner has closed the pool nothing
        # waits for a replacement: the work ends at once.
        if self.closed():
            raise PoolClosed(f"the {self.name}s were closed while {self.name} {actor} had work")
        if self.make_actor is None:
            self.alive[actor] = False
            return
        # Wait for the replacement to start, so that its start-up (imports, environments) is not
        # taken for a hang; one that cannot start is one more failure.
        self.actors[actor] = self.make_actor()
        try:
            self.start(self.actors[actor])
        except (RayError, ray.exceptions.GetTimeoutError, ActorsNotPlaced) as e:
            self.alive[actor] = False
            self.failures += 1
            self.budget.spend(f"the replacement of {self.name} {actor} did not start ({type(e).__name__})", self.name)

    def map(self, submit: Callable[[Any, Any], ray.ObjectRef], items: Sequence[Any]) -> list[Any]:
        """`[ray.get(submit(actor, item)) for item in items]`, spread over the actors.

        An actor runs its items one at a time, in the order submitted, so an item's clock for
        `timeout_s` starts when it starts running: at its submission if its actor was idle, else when
        the item before it on that actor came back (as seen here, so never early)."""
        results: list[Any] = [None] * len(items)
        pending = deque(range(len(items)))
        in_flight: dict[ray.ObjectRef, tuple[int, int]] = {}
        queued: list[deque] = [deque() for _ in self.actors]      # per actor, its refs in running order
        running_since: list[float] = [0.0] * len(self.actors)     # when its first queued item started

        def requeue(actor: int) -> None:
            for ref in queued[actor]:
                pending.appendleft(in_flight.pop(ref)[1])
            queued[actor].clear()

        while pending or in_flight:
            while pending:
                free = [a for a in range(len(self.actors)) if self.alive[a] and len(queued[a]) < self.max_in_flight]
                if not free:
                    break
                actor = min(free, key=lambda a: len(queued[a]))
                item = pending.popleft()
                ref = submit(self.actors[actor], items[item])
                in_flight[ref] = (actor, item)
                if not queued[actor]:
                    running_since[actor] = time.monotonic()
                queued[actor].append(ref)
            if not in_flight:
                raise NoLiveActors(f"all {len(self.actors)} {self.name}s of the pool have died")
            busy = [a for a in range(len(self.actors)) if queued[a]]
            wait_s = None
            if self.timeout_s is not None:
                oldest = min(running_since[a] for a in busy)
                wait_s = max(0.0, oldest + self.timeout_s - time.monotonic())
            ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=wait_s)
            if not ready:                       # an actor's running item ran past the timeout: it is hung
                now = time.monotonic()
                for actor in [a for a in busy if now - running_since[a] >= self.timeout_s]:
                    requeue(actor)
                    self._fail(actor, f"hung (no result in {self.timeout_s:g} s, faults.eval_timeout_s)")
                continue
            for ref in ready:
                if ref not in in_flight:        # requeued with its dead actor's other items
                    continue
                actor, item = in_flight.pop(ref)
                queued[actor].remove(ref)
                running_since[actor] = time.monotonic()          # the next one starts now
                try:
                    results[item] = ray.get(ref)
                except RayActorError as e:
                    pending.appendleft(item)
                    requeue(actor)
                    cause = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
                    self._fail(actor, f"died ({cause[:200]})")
        return results
