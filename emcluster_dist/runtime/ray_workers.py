"""The workers as Ray actors: one learner per policy, a pool of evaluators."""
from __future__ import annotations

import sys
from typing import Any, Callable

import numpy as np
import ray
from ray.exceptions import RayError

from emcluster_dist.collector import Collector
from emcluster_dist.config import Config
from emcluster_dist.evaluator import Evaluator, eval_batch_size, work_items
from emcluster_dist.frame_replay import FrameReplayServer
from emcluster_dist.learner import Learner, replay_spec
from emcluster_dist.replay import ReplayServer
from emcluster_dist.runtime import actors as actor_life
from emcluster_dist.runtime.actors import Ask
from emcluster_dist.runtime.collector_rounds import CollectorRounds
from emcluster_dist.runtime.faults import (AFTER_LOSS, ActorHung, FailureBudget, LastMStep, ReplayLost, StallWatch,
                                          WorkerStartFailed, failure_of, replay_sizes, restore_floor_s,
                                          run_error_inside)
from emcluster_dist.runtime import placement, replay_states
from emcluster_dist.runtime.placement import Placement
from emcluster_dist.runtime.pool import ActorPool
from emcluster_dist.runtime.replay_client import RemoteReplay, Tape
from emcluster_dist.tasks import make_task_set
from emcluster_dist.types import EvalRequest, EvalResult, Plan, PolicyState, RunError, TrainResult


class WatchedLearner(Learner):
    """The learner as an actor: `progress` answers from a thread of its own while `train` runs."""

    @ray.method(concurrency_group="watch")
    def progress(self) -> int:
        return super().progress()


LearnerActor = ray.remote(concurrency_groups={"watch": 1})(WatchedLearner)


EvaluatorActor = ray.remote(Evaluator)
ReplayActor = ray.remote(ReplayServer)
FrameReplayActor = ray.remote(FrameReplayServer)
CollectorActor = ray.remote(Collector)


def replay_actor_class(service: type):
    """The Ray actor class of a replay service class (read from the module when called, so that a test
    can swap one in)."""
    return {ReplayServer: ReplayActor, FrameReplayServer: FrameReplayActor}[service]


class RayWorkers:
    """Implements the driver's `Workers` interface on Ray actors, and survives actor failures.

    A replay-based algorithm gets a replay-buffer actor per policy (unless
    `replay.actor` is false), in one placement group with its learner (one
    node; the replay asks Ray for its memory: runtime.placement); the learner
    reaches it through a RemoteReplay client. With `runtime.collectors`, each policy also gets that many
    collector actors, which play its episodes into the replay actor in rounds
    the learner hands out (runtime.collector_rounds).

    The driver keeps every policy's state as of its last M-step (one fetch per
    M-step); the E-step's evaluators take it from the object store by
    reference (one put per policy per M-step, owned by the driver, so it
    outlives the learner's node), and the assignment is put once per M-step.
    After each M-step the replay actors' sizes are added to the results
    (`replay_size`, for TensorBoard and Prometheus).

    Failures (docs/fault-tolerance.md), each charged to `faults.max_failures`:
    an evaluator that dies or hangs is replaced and its work rescheduled (the
    pool); a learner or replay actor that dies during an M-step is replaced,
    the learner restored to the state it had at the start of that M-step and
    the replay to its rows at that point (from disk with `replay.persist`;
    otherwise a live replay actor is kept as it is and a dead one starts
    empty), and the policy's M-step is redone; a dead collector fails its
    learner's M-step, and is replaced with the learner. Ray places
    replacements on the nodes that are left; a learner's and a replay's go
    into their policy's group, which Ray re-places whole when its node is lost.
    """

    def __init__(self, cfg: Config, placement: Placement, replay_segments: Callable[[int], Any] | None = None,
                 stream=None):
        self.cfg, self.placement, self.n_policies = cfg, placement, placement.n_policies
        n_policies = placement.n_policies
        self.budget = FailureBudget(cfg.faults.max_failures, stream)
        self.start_timeout_s = actor_life.start_timeout_s(cfg.runtime.start_timeout_s, cfg.runtime.address is None)
        # every actor this object made (replacements included), with what it asked Ray for: close() kills them all
        self._spawned: list[tuple[Ask, Any]] = []
        # set by close(): an M-step still running in the driver's other thread (em.schedule overlap, an
        # interrupted driver) then fails instead of replacing the actors close() kills
        self._closing = False
        # (policy, seconds its running M-step has gone without progress): runtime.metrics.RayMetrics.stalled
        self.stall_listener: Callable[[int, float], None] | None = None
        # (policy, life) -> its replay's segment files (observe.replay_segments.segment_files_in), for
        # replay.persist; a slot's life is 0 until a split makes its replay a copy of another's (copy_policy)
        self.replay_segments = replay_segments
        self.replay_life = [0] * n_policies
        if cfg.replay.persist and replay_segments is None:
            raise ValueError("replay.persist needs replay_segments (where the segments go)")
        self.uses_replay_actors = placement.replays
        task_set = make_task_set(cfg.tasks)
        self.n_tasks = len(task_set.names)
        spec = replay_spec(cfg, task_set)
        self.has_replay = spec is not None          # in replay actors, or in the learners' processes
        self.replay_spec = spec if self.uses_replay_actors else None
        # per policy, the placement group its learner and replay actor share (runtime.placement)
        self.groups = [self._make_group(p) for p in range(n_policies)] if placement.grouped else []
        self.replays = [self._make_replay(p) for p in range(n_policies)] if self.uses_replay_actors else []
        self.collectors = [self._make_collectors(p) for p in range(n_policies)]
        self.learners = [self._make_learner(p) for p in range(n_policies)]
        self.evaluators = [self._make_evaluator() for _ in range(placement.evaluators)]
        try:
            self._wait_started(self._spawned)
        except RayError as e:
            self.close()
            raise WorkerStartFailed(f"an actor failed to start: {failure_of(e)[1]}") from None
        except actor_life.ActorsNotPlaced:
            self.close()
            raise
        if cfg.replay.persist and self.replays:
            replay_states.check_run_directory_shared(self)
        self.pool = ActorPool(self.evaluators, make_actor=self._make_evaluator, budget=self.budget,
                              timeout_s=cfg.faults.eval_timeout_s, name="evaluator",
                              start=lambda actor: self._wait_started([self._ask_of(actor)]),
                              closed=lambda: self._closing)
        self.states: list[PolicyState] = self._answer([learner.get_state.remote() for learner in self.learners],
                                                      "a learner's first get_state")
        self._state_refs: list[ray.ObjectRef] | None = None
        # replay.persist: each replay's write to disk of what the last M-step added, asked for as the M-step
        # ends and waited for when needed (the next M-step, a checkpoint), so that it overlaps the E-step and
        # a replay lost between M-steps whose write had finished is replaced from disk, not the run stopped
        self._persisting: list[ray.ObjectRef] | None = None
        self._last_m_step: LastMStep | None = None          # what _persist redoes for a replay lost before its write

    @classmethod
    def start(cls, cfg: Config, n_policies: int, replay_segments: Callable[[int], Any] | None = None,
              stream=None) -> "RayWorkers":
        """Size the actors to the connected cluster (runtime.placement: refusing what does not fit) and
        start them."""
        return cls(cfg, placement.plan(cfg, n_policies), replay_segments=replay_segments, stream=stream)

    # ---------------------------------------------------------------- actors

    def _spawn(self, actor_class, role: str, index: Any, *args, init: dict | None = None, group=None):
        """A new actor of `role` (constructor arguments `args` and `init`) in the placement's slot for it
        (in `group`, the policy's placement group, for a grouped role), recorded with what it asks Ray
        for (for close() and the start deadline)."""
        slot = self.placement.slot(role)
        handle = actor_class.options(**slot.options(group)).remote(*args, **(init or {}))
        self._spawned.append((Ask(role, str(index), slot.resources(), grouped=group is not None), handle))
        return handle

    def _make_group(self, policy: int):
        """`policy`'s placement group: its learner's and its replay's bundles, on one node (STRICT_PACK).
        Ray re-places the group when its node is lost; the replacements go into the same bundles."""
        from ray.util.placement_group import placement_group

        return placement_group(self.placement.group_bundles(), strategy="STRICT_PACK",
                               name=f"emcluster-policy-{policy}-{id(self):x}")

    def _group_of(self, policy: int):
        return self.groups[policy] if self.groups else None

    def nodes(self) -> dict[str, list[str]]:
        """The node id of every policy's learner and replay actor (as the actors report it)."""
        def where(actor):
            return actor.__ray_call__.remote(lambda _: ray.get_runtime_context().get_node_id())

        return {"learner": self._answer([where(a) for a in self.learners], "a learner"),
                "replay": self._answer([where(a) for a in self.replays], "a replay actor")}

    def _answer(self, refs, what: str, floor_s: float = 0.0):
        """`ray.get(refs)` within faults.m_step_stall_s (null: no limit), and at least `floor_s`: the
        calls outside an M-step's watch (state loads, sizes) wait no longer than a stalled M-step may;
        past it the run stops with one line (ActorHung), its last checkpoint intact."""
        stall = self.cfg.faults.m_step_stall_s
        deadline = None if stall is None else max(stall, floor_s)
        try:
            return ray.get(refs, timeout=deadline)
        except ray.exceptions.GetTimeoutError:
            which = "faults.m_step_stall_s" + (f", at least {floor_s:g} s here" if deadline > stall else "")
            raise ActorHung(f"{what} did not answer in {deadline:g} s ({which}): hung; {AFTER_LOSS}") from None

    def _ask_of(self, handle) -> tuple[Ask, Any]:
        return next(pair for pair in reversed(self._spawned) if pair[1] is handle)

    def _wait_started(self, actors: list[tuple[Ask, Any]]) -> None:
        """Every actor of `actors` started within runtime.start_timeout_s, or ActorsNotPlaced."""
        actor_life.wait_started(actors, self.start_timeout_s, progress=actor_life.stderr_progress(self.budget.stream))

    def _make_replay(self, policy: int):
        spec = self.replay_spec
        segments = self.replay_segments(policy, self.replay_life[policy]) if self.cfg.replay.persist else None
        return self._spawn(replay_actor_class(spec.service), "replay", policy, *spec.args,
                           init={"segments": segments, "segment_rows": self.cfg.replay.segment_rows},
                           group=self._group_of(policy))

    def _replay_client(self, policy: int, stream: int | None = None) -> RemoteReplay:
        """A client of `policy`'s replay actor; a collector (one writer among several) writes its own stream."""
        return RemoteReplay(self.replays[policy], self.replay_spec.service, self.cfg.replay.chunk,
                            self.cfg.replay.prefetch, stream)

    def _make_learner(self, policy: int):
        client = self._replay_client(policy) if self.uses_replay_actors else None
        collectors = self.collectors[policy]
        rounds = (CollectorRounds(collectors, self.cfg.runtime.collector_sync_steps,
                                  ordered=self.cfg.runtime.collector_order == "fixed") if collectors else None)
        return self._spawn(LearnerActor, "learner", policy, self.cfg, policy, client, rounds,
                           group=self._group_of(policy))

    def _make_collectors(self, policy: int) -> list:
        """The placement's collector actors for `policy`; under runtime.collector_order fixed each writes
        to a Tape, its rounds' writes made by the learner."""
        def client(i: int) -> RemoteReplay:
            if self.cfg.runtime.collector_order == "fixed":
                return RemoteReplay(Tape(), self.replay_spec.service, self.cfg.replay.chunk, self.cfg.replay.prefetch, i)
            return self._replay_client(policy, stream=i)

        return [self._spawn(CollectorActor, "collector", f"{policy}.{i}", self.cfg, policy, i, client(i))
                for i in range(self.placement.collectors_per_policy)]

    def _all_collectors(self) -> list:
        return [c for per_policy in self.collectors for c in per_policy]

    def _make_evaluator(self, cfg: Config | None = None, label: str | None = None):
        index = label if label is not None else sum(ask.role == "evaluator" for ask, _ in self._spawned)
        return self._spawn(EvaluatorActor, "evaluator", index, cfg or self.cfg)

    def add_evaluators(self, cfg: Config, count: int, label: str = "extra") -> list:
        """`count` more evaluator actors of `cfg` (another E-step setting, for benchmarks) in the
        evaluators' slot, started; close() kills them with the rest."""
        handles = [self._make_evaluator(cfg, f"{label} {i}") for i in range(count)]
        self._wait_started([self._ask_of(h) for h in handles])
        return handles

    def remove(self, handles: list) -> None:
        """Kill these actors of this object's and wait until Ray has their resources back."""
        gone = [pair for pair in self._spawned if any(pair[1] is h for h in handles)]
        self._spawned = [pair for pair in self._spawned if not any(pair[1] is h for h in handles)]
        actor_life.kill_and_release(gone)

    def _restart_policy(self, policy: int, state: PolicyState, replay_rows: int | None,
                        replay_lost: bool = False) -> None:
        """A new learner (and replay actor and collectors, where needed) for `policy`, restored to
        `state` and `replay_rows`. `replay_lost`: the replay is already known hung or dead (it failed
        its size after the M-step), so it is replaced without being asked again."""
        actor_life.kill(self.learners[policy])
        for collector in self.collectors[policy]:
            actor_life.kill(collector)
        if self.uses_replay_actors:
            old = self.replays[policy]
            if self.cfg.replay.persist:
                actor_life.kill(old)
                self.replays[policy] = self._make_replay(policy)
                self._wait_started([self._ask_of(self.replays[policy])])
                self._answer(self.replays[policy].restore.remote(replay_rows),
                             f"the new replay actor of policy {policy}, restoring its rows from disk,",
                             restore_floor_s(replay_rows))
            elif replay_lost or not self._replay_answers(old):
                actor_life.kill(old)
                self.replays[policy] = self._make_replay(policy)
                print(f"warning: the replay of policy {policy} was lost and starts empty "
                      "(replay.persist keeps it on disk)", file=self.budget.stream or sys.stderr)
        self.collectors[policy] = self._make_collectors(policy)
        self.learners[policy] = self._make_learner(policy)
        fresh = {id(h) for h in [self.learners[policy], *self.collectors[policy], *self.replays[policy:policy + 1]]}
        self._wait_started([pair for pair in self._spawned if id(pair[1]) in fresh])
        self._answer(self.learners[policy].set_state.remote(state), f"the new learner of policy {policy}'s set_state")

    def _replay_answers(self, replay) -> bool:
        """Whether `replay` answers its size within min(60 s, faults.m_step_stall_s): one that does not is
        as lost as a dead one (it may be hung)."""
        stall = self.cfg.faults.m_step_stall_s
        try:
            ray.get(replay.size.remote(), timeout=min(60.0, stall) if stall else 60.0)
        except (RayError, ray.exceptions.GetTimeoutError):
            return False
        return True

    def acting(self) -> dict[str, list]:
        """Each actor's acting precision (precision.Choice), by role: runtime.inference_dtype as each
        resolved it on its own hardware."""
        def choice(actor):
            return actor.__ray_call__.remote(lambda worker: worker.acting)

        roles = {"evaluator": self.pool.actors, "learner": self.learners, "collector": self._all_collectors()}
        return {role: self._answer([choice(a) for a in actors], f"a {role}") for role, actors in roles.items()
                if actors}

    # ---------------------------------------------------------------- E-step

    def _states(self) -> list[ray.ObjectRef]:
        if self._state_refs is None:
            self._state_refs = [ray.put(s) for s in self.states]
        return self._state_refs

    def work_items(self, pairs: list[tuple[int, int]],
                   request: EvalRequest | None = None) -> list[tuple[int, list[int]]]:
        """(policy, tasks) items (evaluator.work_items): whole fixed batches, about two items per evaluator."""
        return work_items(pairs, eval_batch_size(self.cfg, request, self.n_tasks), len(self.pool.actors))

    # the driver may run an E-step (evaluate, on a snapshot) and an M-step (train) at once, in two threads
    concurrent = True

    def snapshot(self) -> list[ray.ObjectRef]:
        """The policies as the last M-step left them, in the object store: what `evaluate` scores when
        handed it, whatever M-step runs meanwhile."""
        return list(self._states())

    def evaluate(self, iteration: int, pairs: list[tuple[int, int]],
                 request: EvalRequest | None = None, snapshot: list[ray.ObjectRef] | None = None) -> list[EvalResult]:
        """The pairs' scores for `request` (default the full E-step) on the policies of the last M-step (or
        of `snapshot`), the work spread over the evaluator pool."""
        states = snapshot if snapshot is not None else self._states()
        try:
            chunks = self.pool.map(
                lambda actor, item: actor.evaluate.remote(iteration, item[0], states[item[0]], item[1], request),
                self.work_items(pairs, request))
        except RayError as e:
            inner = run_error_inside(e)
            if inner is not None:
                raise inner from None
            raise
        return [r for chunk in chunks for r in chunk]

    # ---------------------------------------------------------------- M-step

    def train(self, iteration: int, plan: Plan | np.ndarray, policies: list[int] | None = None) -> list[TrainResult]:
        """The M-steps of `policies` (default every learner), concurrently. A learner that dies or hangs in
        its M-step, or a replay that dies or hangs in it or in the size asked after it, is restarted and
        that policy's M-step redone from the state and replay rows it started with, one failure each.
        Policies left out (retired, em.n_policies auto) keep their state."""
        plan_ref = ray.put(Plan.of(plan))
        replay_rows = self._persist() if self.cfg.replay.persist else [None] * self.n_policies
        chosen = list(range(self.n_policies)) if policies is None else list(policies)
        last = LastMStep(iteration, plan_ref, chosen, self.states, replay_rows)
        results, states, sizes = self._m_steps(last, chosen)
        for policy, size in sizes.items():
            results[policy].metrics["replay_size"] = float(size)
        self.states = states
        self._state_refs = None
        if self.cfg.replay.persist:
            # asked now, waited for at the next M-step or checkpoint; a replay lost before its write is done
            # gets this M-step redone (_persist)
            self._persisting = [r.persist.remote() for r in self.replays]
            self._last_m_step = last
        return [results[policy] for policy in chosen]

    def _m_steps(self, last: LastMStep, chosen: list[int]) -> tuple[list, list, dict[int, int]]:
        """Run M-step `last` of the `chosen` policies to the end, each failure redone: (results, states,
        replay sizes)."""
        iteration, start_states, replay_rows = last.iteration, last.start_states, last.replay_rows
        watch = StallWatch(self.cfg.faults.m_step_stall_s, self.stall_listener)
        running: dict[int, tuple[ray.ObjectRef, ray.ObjectRef]] = {}

        def submit(policy: int) -> None:
            learner = self.learners[policy]
            running[policy] = learner.train.remote(iteration, last.plan_ref), learner.get_state.remote()
            watch.started(policy)

        def redo(policy: int, what: str, replay_lost: bool = False) -> None:
            """One failure (`what`) spent; the policy on new actors, its M-step submitted again.
            `replay_lost`: its replay failed its size, so it is not asked again (_restart_policy)."""
            if self._closing:
                raise RunError("the workers were closed during the M-step")
            self.budget.spend(what, "learner")
            self._restart_policy(policy, start_states[policy], replay_rows[policy], replay_lost)
            submit(policy)

        for policy in chosen:
            submit(policy)
        results: list[TrainResult | None] = [None] * self.n_policies
        states: list[PolicyState | None] = list(self.states)
        sizes: dict[int, int] = {}
        while running:
            self._run_m_steps(iteration, running, watch, results, states, redo)
            if self.replays:
                got, failed = replay_sizes(self.replays, iteration, [p for p in chosen if p not in sizes],
                                            self.cfg.faults.m_step_stall_s)
                sizes.update(got)
                for policy, what in failed.items():
                    redo(policy, what, replay_lost=True)
        return results, states, sizes

    def _run_m_steps(self, iteration: int, running: dict, watch: StallWatch, results: list, states: list,
                     redo: Callable[[int, str], None]) -> None:
        """Wait for the `running` M-steps (policy -> train and get_state refs) into `results` and `states`;
        a learner past the watch's deadline, or one that died, is handed to `redo`, which submits it again."""
        while running:
            done, _ = ray.wait([refs[1] for refs in running.values()], num_returns=1, timeout=watch.poll_s)
            if not done:
                for policy in watch.stalled({p: self.learners[p] for p in running}):
                    redo(policy, f"the learner of policy {policy} made no progress for {watch.stall_s:g} s during "
                                 f"the M-step of iteration {iteration} (faults.m_step_stall_s): hung")
                continue
            policy = next(p for p, refs in running.items() if refs[1] == done[0])
            train_ref, state_ref = running.pop(policy)
            watch.ended(policy)
            try:
                results[policy], states[policy] = ray.get([train_ref, state_ref])
            except RayError as e:
                inner = run_error_inside(e)
                if inner is not None:
                    raise inner from None
                if self._closing:
                    raise
                verb, cause = failure_of(e)
                redo(policy, f"the learner of policy {policy} {verb} during the M-step of iteration {iteration} "
                             f"({cause})")

    def train_one(self, policy: int, iteration: int, plan: Plan | np.ndarray, budget: int) -> TrainResult:
        """One policy's M-step of `budget` env steps, without the failure handling of `train` (benchmarks)."""
        return ray.get(self.learners[policy].train.remote(iteration, Plan.of(plan), budget))

    # ---------------------------------------------------------------- states

    def get_states(self) -> list[PolicyState]:
        """The policies' states after the last M-step; with `replay.persist` each carries its replay's
        row count (counter `replay_rows`), everything up to which is on disk."""
        if not self.cfg.replay.persist:
            return list(self.states)
        return replay_states.with_replay_rows(self.states, self._persist(), self.replay_life)

    def _persist(self) -> list[int]:
        """Every replay's rows on disk; their counts. A replay actor that died between M-steps before the
        last M-step's rows were on disk has lost them: that policy's M-step is redone on new actors
        from the state and rows it started with (one failure; the redone M-step is the same), and its
        rows written again. One whose write had finished has them all, and is replaced from there when
        the next M-step finds it dead."""
        refs, self._persisting = self._persisting or [r.persist.remote() for r in self.replays], None
        deadline = self.cfg.faults.m_step_stall_s
        rows = []
        for policy, ref in enumerate(refs):
            try:
                rows.append(int(ray.get(ref, timeout=deadline)))
            except ray.exceptions.GetTimeoutError:
                raise ReplayLost(f"the replay actor of policy {policy} did not finish writing its rows to disk in "
                                 f"{deadline:g} s (faults.m_step_stall_s; a stalled disk?); {AFTER_LOSS}") from None
            except RayError as e:
                verb, cause = failure_of(e)
                what = f"the replay actor of policy {policy} {verb} between M-steps ({cause})"
                last = self._last_m_step
                if last is None or policy not in last.chosen or self._closing:
                    raise ReplayLost(f"{what}; {AFTER_LOSS}") from None
                self.budget.spend(f"{what}, the last M-step's rows not yet on disk: that M-step redone", "replay")
                self._restart_policy(policy, last.start_states[policy], last.replay_rows[policy], True)   # lost
                self._m_steps(last, [policy])
                rows.append(int(self._answer(self.replays[policy].persist.remote(),
                                             f"the new replay actor of policy {policy}'s write to disk")))
        self._last_m_step = None
        return rows

    def set_states(self, states: list[PolicyState]) -> None:
        """Load checkpointed states into the learners (and replays, with `replay.persist`)."""
        self._persisting, self._last_m_step = None, None
        if self.cfg.replay.persist:
            replay_states.restore_replays(self, states)
        states = replay_states.without_replay_rows(states)
        self._answer([learner.set_state.remote(s) for learner, s in zip(self.learners, states, strict=True)],
                     "a learner's set_state")
        self.states = states
        self._state_refs = None

    def copy_policy(self, src: int, dst: int) -> None:
        """Policy `dst` becomes a copy of policy `src` after the last M-step (em.n_policies grow: a child
        from its parent): the learner's state (weights, optimiser state, counters) and, where the policy
        has one, its replay (runtime.replay_states)."""
        # with replay.persist, every replay's rows on disk first (a lost one's M-step redone)
        rows = self._persist() if self.cfg.replay.persist else None
        state = self.states[src]
        self._answer(self.learners[dst].set_state.remote(state), "a learner's set_state")
        if self.has_replay:
            replay_states.copy_replay(self, src, dst, None if rows is None else rows[src])
        self.states = [state if p == dst else s for p, s in enumerate(self.states)]
        self._state_refs = None
        self._persisting = None           # the next M-step or checkpoint asks every replay afresh

    def close(self, wait: bool = True) -> None:
        """Kill every actor this object made (replacements and ones a caller took over included) and,
        with `wait`, wait until Ray has their resources back (what actors asked for next need; an
        interrupted sweep, which starts none, does not wait)."""
        self._closing = True
        spawned, self._spawned = self._spawned, []
        groups, self.groups = self.groups, []
        needs = self.placement.group_needs() if groups else {}
        actor_life.kill_and_release(spawned, groups=[(g, needs) for g in groups],
                                    **({} if wait else {"timeout_s": 0.0}))

