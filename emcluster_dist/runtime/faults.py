"""How many actor failures a run survives, and the one line it stops with after that; how a failure is
named, the errors that stop a run, the M-step's stall watch, how long a replay's restore is waited for
and the replays' sizes asked after an M-step."""
from __future__ import annotations

import re
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import ray
from ray.exceptions import RayError, RayTaskError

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
        # under em.schedule overlap the E-step's evaluators and the M-step's learners fail in two threads
        self._lock = threading.Lock()
        # called with (actor kind, whether the run recovers) on every failure: the Prometheus counters
        self.listener = None

    def spend(self, what: str, actor: str = "actor") -> None:
        """Record the failure `what` of an `actor` kind; raise TooManyFailures if it is one too many."""
        with self._lock:
            self.events.append(what)
            count = len(self.events)
        if self.listener is not None:
            self.listener(actor, count <= self.limit)
        if count > self.limit:
            raise TooManyFailures(f"{what}; that is failure {count}, more than faults.max_failures="
                                  f"{self.limit}: the run stops with its last checkpoint intact "
                                  "(continue with --resume)")
        print(f"warning: {what}; recovering (failure {count} of {self.limit} survivable)",
              file=self.stream or sys.stderr, flush=True)


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def failure_of(e: RayError) -> tuple[str, str]:
    """('died', cause) for a dead actor, ('failed', cause) for an exception raised inside it (a
    dead replay actor among them); the cause is the last line of Ray's report."""
    lines = [l.strip() for l in _ANSI.sub("", str(e)).splitlines() if l.strip()]
    return ("failed" if isinstance(e, RayTaskError) else "died"), (lines[-1] if lines else type(e).__name__)


# A restore reads every segment of a policy's replay from disk (segments are not pruned), so it
# takes longer the longer the run, and it reports no progress while it reads: faults.m_step_stall_s,
# a deadline on an M-step's progress (seconds where a test wants hung M-steps found fast, minutes on
# a cluster), says nothing about it. So a restore waits at least RESTORE_FLOOR_S, and at least its
# rows at RESTORE_ROWS_PER_S: a floor far under the rate measured (a MinAtar frame log, 118,000
# rows/s on 2 busy cores), so that a week's log on a slow network disk is still restored and a hung
# replay actor is still found in bounded time. (It was added when a 4 s stall deadline in the chaos
# soak cut a restore short; the reason to keep it is the one above, which holds on any cluster.)
RESTORE_FLOOR_S = 60.0
RESTORE_ROWS_PER_S = 5_000.0


def restore_floor_s(rows: int | None) -> float:
    """The least a replay's restore of `rows` rows is waited for."""
    return max(RESTORE_FLOOR_S, (rows or 0) / RESTORE_ROWS_PER_S)

class ReplayLost(RunError):
    """A replay actor died where its newest rows were not on disk yet."""


# what a stopped run keeps: a stop before the first checkpoint has none to resume from
AFTER_LOSS = ("continue with --resume, from the last checkpoint (intact; a run stopped before its first "
              "checkpoint starts over)")


class RunDirectoryNotShared(RunError):
    """replay.persist, and a replay actor on a node that does not see the driver's run directory: its
    segments would land on that node's own disk, where a resume or a replacement elsewhere cannot
    find them. A deployment's error: exit 2, as a config's."""

    exit_code = 2


def replays_see(replays: list, run_dir, answer: Callable) -> list[int]:
    """The policies whose replay actor does not see a file the driver has just written in `run_dir`
    (`answer` gets the actors' answers, with the actor-call deadline)."""
    import os

    from emcluster_dist.observe.run_dir import shared_probe

    with shared_probe(run_dir) as probe:
        seen = answer([r.__ray_call__.remote(lambda _, p=str(probe): os.path.exists(p)) for r in replays])
    return [policy for policy, ok in enumerate(seen) if not ok]


class ActorHung(RunError):
    """An actor did not answer a call outside the M-step and its redo (a state load, a restore, a node
    query) within faults.m_step_stall_s."""


class WorkerStartFailed(RunError):
    """An actor raised while starting (for example a GPU learner whose torch sees no CUDA device)."""


class StallWatch:
    """Which running M-steps made no progress (Learner.progress) for `stall_s` seconds; a learner that
    does not answer within a few seconds counts as making none."""

    def __init__(self, stall_s: float | None, listener: Callable[[int, float], None] | None = None):
        self.stall_s = stall_s
        self.poll_s = None if stall_s is None else min(30.0, max(0.2, stall_s / 4))
        self._seen: dict[int, tuple[int | None, float]] = {}     # policy -> (progress, when it last grew)
        # told (policy, seconds since its progress last grew) at every poll: the Prometheus gauge
        # emcluster_learner_stalled_seconds (runtime.metrics), 0 once the policy's M-step is over
        self.listener = listener

    def started(self, policy: int) -> None:
        self._seen[policy] = (None, time.monotonic())

    def stalled(self, learners: dict[int, Any]) -> list[int]:
        """The policies of `learners` (policy -> actor) past the deadline."""
        refs = {policy: actor.progress.remote() for policy, actor in learners.items()}
        ready, _ = ray.wait(list(refs.values()), num_returns=len(refs), timeout=min(10.0, self.poll_s))
        now, out = time.monotonic(), []
        for policy, ref in refs.items():
            value, since = self._seen[policy]
            if ref in ready:
                try:
                    got = int(ray.get(ref))
                except RayError:                      # dead: the M-step's own call reports it
                    continue
                if got != value:
                    self._seen[policy] = (got, now)
                    self._tell(policy, 0.0)
                    continue
            self._tell(policy, now - since)
            if now - since >= self.stall_s:
                out.append(policy)
        return out

    def ended(self, policy: int) -> None:
        self._tell(policy, 0.0)

    def _tell(self, policy: int, seconds: float) -> None:
        if self.listener is not None:
            self.listener(policy, seconds)


def run_error_inside(e: RayError) -> RunError | None:
    """The RunError an actor raised (non-finite data, a GPU it cannot use): retrying cannot help."""
    cause = getattr(e, "cause", None)
    if isinstance(e, RayTaskError) and isinstance(cause, RunError):
        return type(cause)(str(cause))
    return None


def replay_sizes(replays: list, iteration: int, policies: list[int],
                 stall: float | None) -> tuple[dict[int, int], dict[int, str]]:
    """The replay sizes of `policies` after their M-steps, all waited for within faults.m_step_stall_s
    (null: no limit); and what happened to each replay that did not answer in time (hung: the M-step's
    watch ends with the learner's last batch, so a replay that hangs then is seen only here) or died."""
    refs = {policy: replays[policy].size.remote() for policy in policies}
    ready, _ = ray.wait(list(refs.values()), num_returns=len(refs), timeout=stall)
    sizes, failed = {}, {}
    for policy, ref in refs.items():
        which = f"the replay actor of policy {policy}"
        after = f"after the M-step of iteration {iteration}"
        if ref not in ready:
            failed[policy] = f"{which} did not answer its size in {stall:g} s {after} (faults.m_step_stall_s): hung"
            continue
        try:
            sizes[policy] = int(ray.get(ref))
        except RayError as e:
            verb, cause = failure_of(e)
            failed[policy] = f"{which} {verb} {after} ({cause})"
    return sizes, failed


@dataclass(frozen=True)
class LastMStep:
    """An M-step as it started: what a policy's redo needs (its iteration and plan, the policies it
    trained, their states and replay rows at its start; the rows are on disk)."""

    iteration: int
    plan_ref: Any
    chosen: list[int]
    start_states: list
    replay_rows: list[int | None]
