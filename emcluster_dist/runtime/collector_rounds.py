"""The learner's side of its collector actors (runtime.collectors): rounds handed out on ray.wait.

The learner (learner.Learner) asks for rounds to start and polls for those
that are back; each poll hands the collector whose round came back its next
one at once, with the learner's newest acting weights, put in the object
store once per weights version (not once per update: a full-size IQN network
is 7 MB). Rounds are at most `sync_steps` steps, handed out until the M-step's
budget is promised; after that each collector gets a last round that
finishes its episode in progress.
"""
from __future__ import annotations

from typing import Callable

import ray
from ray.exceptions import RayTaskError

from emcluster_dist.types import Collected, PolicyState, RunError


class CollectorRounds:
    """`ordered` (runtime.collector_order fixed): rounds are taken in the order handed out, and only when
    the learner waits (no updates owed), so which data each update sees and which weights each round
    starts from are the same on every run; the rounds carry their replay writes for the learner to make."""

    def __init__(self, actors: list, sync_steps: int, ordered: bool = False):
        self.actors, self.sync_steps, self.ordered = actors, sync_steps, ordered
        self._running: dict[ray.ObjectRef, tuple[int, bool]] = {}    # round -> (collector, is its last)

    def __len__(self) -> int:
        return len(self.actors)

    @property
    def running(self) -> bool:
        return bool(self._running)

    def start(self, iteration: int, plan, budget: int, version: int,
              weights: Callable[[], PolicyState]) -> None:
        """Hand every collector its first round of the M-step of `iteration`."""
        self._iteration, self._plan = iteration, plan
        self._budget, self._promised = budget, 0
        self._version, self._weights = None, None
        for index in range(len(self.actors)):
            self._hand_out(index, version, weights)

    def _hand_out(self, index: int, version: int, weights: Callable[[], PolicyState]) -> None:
        if version != self._version:
            self._version, self._weights = version, ray.put(weights())
        steps = max(0, min(self.sync_steps, self._budget - self._promised))
        self._promised += steps
        ref = self.actors[index].collect.remote(self._iteration, self._plan, self._weights, steps, steps == 0)
        self._running[ref] = (index, steps == 0)

    def poll(self, wait: bool, version: int, weights: Callable[[], PolicyState]) -> list[Collected]:
        """The rounds that are back (waiting for one if `wait`); their collectors get their next rounds.

        `version` names the learner's current weights (its update count);
        `weights()` is called for them only when a round is handed out and
        they changed. A collector that raised a RunError (non-finite data)
        re-raises it here; one that died raises Ray's error.
        """
        if not self._running:
            return []
        if self.ordered:
            if not wait:
                return []
            ready = [next(iter(self._running))]        # the oldest round handed out, waited for
        else:
            ready, _ = ray.wait(list(self._running), num_returns=1, timeout=None if wait else 0)
        out = []
        for ref in ready:
            index, last = self._running.pop(ref)
            try:
                out.append(ray.get(ref))
            except RayTaskError as e:
                if isinstance(e.cause, RunError):
                    raise type(e.cause)(str(e.cause)) from None
                raise
            if not last:
                self._hand_out(index, version, weights)
        return out

    def __getstate__(self):
        # Shipped to the learner actor before any use: the handles and the setting travel.
        return {"actors": self.actors, "sync_steps": self.sync_steps, "ordered": self.ordered}

    def __setstate__(self, state):
        self.__init__(state["actors"], state["sync_steps"], state["ordered"])
