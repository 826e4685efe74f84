"""How many actor failures a run survives, and the one line it stops with after that."""
from __future__ import annotations

import sys

from emcluster_dist.types import RunError


class TooManyFailures(RunError):
    """More actor failures than faults.max_failures; the last checkpoint is intact."""


class FailureBudget:
    """Counts failures the runtime recovered from; the one past `limit` stops the run.

    Each recovery prints one warning line to stderr naming what failed, so a
    run that survives is still visibly a run that had trouble.
    """

    def __init__(self, limit: int, stream=None):
        self.limit = limit
        self.events: list[str] = []
        self.stream = stream
        # called with (actor kind, whether the run recovers) on every failure: the Prometheus counters
        self.listener = None

    def spend(self, what: str, actor: str = "actor") -> None:
        """Record the failure `what` of an `actor` kind; raise TooManyFailures if it is one too many."""
        self.events.append(what)
        if self.listener is not None:
            self.listener(actor, len(self.events) <= self.limit)
        if len(self.events) > self.limit:
            raise TooManyFailures(f"{what}; that is failure {len(self.events)}, more than faults.max_failures="
                                  f"{self.limit}: the run stops with its last checkpoint intact "
                                  "(continue with --resume)")
        print(f"warning: {what}; recovering (failure {len(self.events)} of {self.limit} survivable)",
              file=self.stream or sys.stderr, flush=True)
