"""The E/M loop, written against the workers' and the observer's interfaces.

Nothing here knows about Ray or files: `Workers` is implemented by the Ray
runtime (actors) and by an in-process runtime (tests); `Observer` by the
observation layer (TensorBoard, Parquet, checkpoints, console).

Two schedules (em.schedule):

- sync (the paper): E-step k scores the policies, then M-step k trains them on
  its assignment.
- overlap: iteration 0 is as in sync (the first E-step scores the untrained
  policies; the first M-step trains on its assignment). From iteration k = 1
  on, E-step k scores a snapshot of the policies as M-step k-1 left them while
  M-step k trains them on the plan of E-step k-1 and the policies live after it:
  one iteration stale. The final E-step runs alone after the last M-step, so the
  summary scores the last policies. The E-step's rules (em/rules.py) are called
  as in sync, blind: each M-step takes the plan and the live policies of the
  E-step before it (docs/configs.md, em.schedule, says what that means for each
  option). A checkpoint is written after both halves of an iteration, and a
  resume rebuilds the pending plan from the last E-step's returns and
  assignment, so it continues exactly.
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Any, Callable, Protocol

import numpy as np

from emcluster_dist.config import Config
from emcluster_dist.em import rules as em_rules
from emcluster_dist.types import EvalCost, EvalRequest, EvalResult, LoopState, Plan, PolicyState, TrainResult


class Workers(Protocol):
    """The driver's view of the evaluators and learners, wherever they run.

        results = w.evaluate(it, pairs, request)  # E-step: score pairs on the policies of the last M-step
                                                  # (request: what to play, from the scoring rule)
        trained = w.train(it, plan, policies)     # M-step: those policies (None: all), concurrently
        states  = w.get_states()                  # for checkpoints

    em.schedule overlap also uses `snap = w.snapshot()` (the policies as the last M-step left them)
    and `w.evaluate(it, pairs, request, snap)`, which scores that snapshot while `w.train` runs in
    another thread if `w.concurrent`, and before it otherwise.
    """

    concurrent: bool

    def evaluate(self, iteration: int, pairs: list[tuple[int, int]],
                 request: EvalRequest | None = None, snapshot: Any = None) -> list[EvalResult]: ...

    def snapshot(self) -> Any: ...

    def train(self, iteration: int, plan: Plan, policies: list[int] | None = None) -> list[TrainResult]: ...

    def get_states(self) -> list[PolicyState]: ...

    def set_states(self, states: list[PolicyState]) -> None: ...

    def copy_policy(self, src: int, dst: int) -> None: ...      # em.n_policies grow: a child from its parent


class Observer(Protocol):
    """Where the loop reports; the observation layer writes it to disk and the console. An E-step
    rule's own metrics (em/rules.py: its records) come through `record`."""

    def e_step(self, iteration: int, loop: LoopState, returns: np.ndarray, assignment: np.ndarray,
               wall_s: float, cost: EvalCost) -> None: ...

    def record(self, iteration: int, loop: LoopState, key: str, value: np.ndarray | float) -> None: ...

    def split(self, iteration: int, loop: LoopState, event) -> None: ...     # em.n_policies grow's tree (em/grow.py)

    def m_step(self, iteration: int, loop: LoopState, results: list[TrainResult], wall_s: float) -> None: ...

    def checkpoint(self, loop: LoopState, states: list[PolicyState]) -> None: ...

    def finish(self, summary: dict) -> None: ...


class Beside:
    """`call()` in a daemon thread: `result()` waits for it and returns its value or raises its error.
    A daemon, so that an interrupted driver (Ctrl-C, SIGTERM) exits without waiting for it; the
    workers' close() then ends what it waits on."""

    def __init__(self, call: Callable[[], Any]):
        self._value: Any = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(call,), name="emcluster-m-step", daemon=True)
        self._thread.start()

    def _run(self, call) -> None:
        try:
            self._value = call()
        except BaseException as e:  # handed to the caller by result()  # noqa: BLE001
            self._error = e

    def wait(self) -> None:
        self._thread.join()

    def result(self) -> Any:
        self.wait()
        if self._error is not None:
            raise self._error
        return self._value


class Driver:
    """Runs iterations `loop.iteration .. em.iterations - 1`, then a final E-step.

    Each iteration: E-step (score the strategy's pairs, assign), M-step (every
    policy trains T_M steps on its tasks), checkpoint when due. The first
    E-step scores the untrained policies, as in the paper's Algorithm 1.
    """

    def __init__(self, cfg: Config, task_names: tuple[str, ...], workers: Workers, observer: Observer):
        self.cfg, self.task_names = cfg, task_names
        self.workers, self.observer = workers, observer
        self.rules = em_rules.build_rules(cfg.em, len(task_names), cfg.seed)
        self.strategy = self.rules.strategy

    @property
    def n_policies(self) -> int:
        return self.strategy.n_policies

    def _score(self, iteration: int, snapshot: Any = None) -> tuple[em_rules.Scores, float]:
        """E-step `iteration`'s scores of the strategy's pairs (on `snapshot`, if given), and its seconds."""
        start = time.perf_counter()
        evaluate = self.workers.evaluate
        play = ((lambda pairs, request: evaluate(iteration, pairs, request)) if snapshot is None else
                (lambda pairs, request: evaluate(iteration, pairs, request, snapshot)))  # only overlap snapshots
        scores = self.rules.scoring.score(self.strategy.pairs(), self.n_policies, len(self.task_names), play)
        return scores, time.perf_counter() - start

    def _assign(self, iteration: int, loop: LoopState, scores: em_rules.Scores, wall_s: float) -> Plan:
        """Assign by `scores`, report the E-step; returns the plan an M-step trains on."""
        assignment = self.strategy.assign(scores.candidates)
        self.strategy.observe(scores.returns, assignment)
        # em.n_policies grow: a split's child starts as a copy of its parent, before the M-step trains them apart
        events = self.strategy.take_events() if hasattr(self.strategy, "take_events") else []
        for event in events:
            if event.kind == "split":
                self.workers.copy_policy(event.parent, event.first)
                self.workers.copy_policy(event.parent, event.second)
        loop.eval_steps += scores.cost.spent
        loop.eval_steps_full += scores.cost.full
        loop.returns.append(scores.returns)
        loop.assignments.append(assignment)
        self.observer.e_step(iteration, loop, scores.returns, assignment, wall_s, scores.cost)
        for event in events:
            self.observer.split(iteration, loop, event)
        plan, records = self.rules.planning.plan(scores.returns, assignment)
        trial = self.strategy.training_sets() if hasattr(self.strategy, "training_sets") else None
        if trial is not None:                # em.n_policies grow: a split on trial trains its three apart
            sets, shares = trial
            t_m = self.cfg.em.steps_per_m_step
            plan = Plan.with_sets(assignment, sets, self.n_policies,
                                  {p: max(1, round(t_m * share)) for p, share in shares.items()})
        for key, value in records.items():
            self.observer.record(iteration, loop, key, value)
        return plan

    def _e_step(self, iteration: int, loop: LoopState) -> Plan:
        return self._assign(iteration, loop, *self._score(iteration))

    def _m_step(self, iteration: int, plan: Plan, policies: list[int]) -> tuple[list[TrainResult], float]:
        start = time.perf_counter()
        return self.workers.train(iteration, plan, policies), time.perf_counter() - start

    def _overlapped(self, iteration: int, loop: LoopState, plan: Plan) -> tuple[Plan, list[TrainResult], float]:
        """E-step `iteration` on a snapshot beside M-step `iteration` on `plan` (the E-step before) and the
        policies live now; returns (E-step `iteration`'s plan, the M-step's results and seconds). An
        error in either half surfaces after both have ended."""
        live = self.strategy.live_policies()
        snapshot = self.workers.snapshot()
        if not getattr(self.workers, "concurrent", False):     # in one process: the E-step first
            next_plan = self._assign(iteration, loop, *self._score(iteration, snapshot))
            return (next_plan, *self._m_step(iteration, plan, live))
        m_step = Beside(lambda: self._m_step(iteration, plan, live))
        try:
            scores, e_wall = self._score(iteration, snapshot)
        except Exception:
            m_step.wait()          # an E-step error surfaces once the M-step has ended (or failed too)
            raise
        next_plan = self._assign(iteration, loop, scores, e_wall)
        trained, m_wall = m_step.result()
        return next_plan, trained, m_wall

    def run(self, loop: LoopState | None = None) -> dict:
        """Run to the end (from `loop`, a resumed state, if given) and return the summary."""
        loop = loop or LoopState()
        self.strategy.restore(loop.assignments, loop.returns)     # a strategy's state after the E-steps done
        session_start = time.perf_counter()
        wall_before = loop.wall_time_s
        iterations = self.cfg.em.iterations
        every = self.cfg.observe.checkpoint_every
        overlap = self.cfg.em.schedule == "overlap"
        # under overlap, the plan of the last E-step, which the next M-step trains on (rebuilt on a resume:
        # planning is a function of the E-step's returns and assignment)
        plan = self.rules.planning.plan(loop.returns[-1], loop.assignments[-1])[0] if overlap and loop.returns else None
        while loop.iteration < iterations:
            it = loop.iteration
            if overlap and it > 0:
                plan, trained, m_wall = self._overlapped(it, loop, plan)
            else:
                plan = self._e_step(it, loop)
                # the strategy's live policies train (None: all)
                trained, m_wall = self._m_step(it, plan, self.strategy.live_policies())
            loop.env_steps += sum(r.env_steps for r in trained)
            for r in trained:
                if r.warmed_again:
                    loop.warmed_again.append({"policy": r.policy, "iteration": it, "steps": r.warmed_again})
                    print(f"warning: policy {r.policy} found its replay empty at the M-step of iteration {it} "
                          f"(replay.persist is off): it warmed up again for {r.warmed_again:,} steps, so this run "
                          "is not the uninterrupted one (summary.json: warmed_again)", file=sys.stderr)
            loop.iteration = it + 1
            loop.wall_time_s = wall_before + time.perf_counter() - session_start
            self.observer.m_step(it, loop, trained, m_wall)
            if loop.iteration % every == 0 or loop.iteration == iterations:
                self.observer.checkpoint(loop, self.workers.get_states())
        self._e_step(iterations, loop)
        returns, assignment = loop.returns[-1], loop.assignments[-1]
        held_out = self.workers.evaluate(0, em_rules.held_out_pairs(assignment), em_rules.held_out_request(self.cfg.em))
        loop.wall_time_s = wall_before + time.perf_counter() - session_start
        summary = self.summary(loop, returns, assignment, held_out)
        self.observer.finish(summary)
        return summary

    def summary(self, loop: LoopState, returns: np.ndarray, assignment: np.ndarray,
                held_out: list[EvalResult]) -> dict:
        """The run's result: the final assignment and the assigned policy's return per task, as the last
        E-step scored it (the episodes that chose it) and held out (fresh start states, em/rules.py)."""
        n_tasks = len(self.task_names)
        assigned = returns[assignment, np.arange(n_tasks)]
        fresh = em_rules.returns_matrix(held_out, self.n_policies, n_tasks)[assignment, np.arange(n_tasks)]
        clusters = [[self.task_names[t] for t in np.flatnonzero(assignment == p)] for p in range(self.n_policies)]
        return {
            "tasks": list(self.task_names),
            "assignment": [int(a) for a in assignment],
            "returns": [float(r) for r in assigned],
            "mean_return": float(np.mean(assigned)),
            "held_out_returns": [float(r) for r in fresh],
            "held_out_mean": float(np.mean(fresh)),
            "held_out_eval_steps": int(sum(r.steps for r in held_out)),
            "clusters": clusters,
            "strategy": self.cfg.em.strategy,
            "n_policies": self.n_policies,
            "live_policies": em_rules.live_policies(returns),
            "iterations": self.cfg.em.iterations,
            "env_steps": int(loop.env_steps),
            "eval_steps": int(loop.eval_steps),
            "eval_saved_share": EvalCost(loop.eval_steps, loop.eval_steps_full).saved,
            "wall_time_s": float(loop.wall_time_s),
            # how it was made: uninterrupted, or every resume exact and no replay lost (docs/fault-tolerance.md)
            "exact": all(r["exact"] for r in loop.resumes) and not loop.warmed_again,
            "resumes": loop.resumes,
            "warmed_again": loop.warmed_again,
        }
