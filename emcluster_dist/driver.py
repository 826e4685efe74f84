"""The E/M loop, written against the workers' and the observer's interfaces.

Nothing here knows about Ray or files: `Workers` is implemented by the Ray
runtime (actors) and by an in-process runtime (tests); `Observer` by the
observation layer (TensorBoard, Parquet, checkpoints, console).
"""
from __future__ import annotations

import time
from typing import Protocol

import numpy as np

from emcluster_dist.config import Config
from emcluster_dist.em import rules as em_rules
from emcluster_dist.types import EvalCost, EvalRequest, EvalResult, LoopState, Plan, PolicyState, TrainResult


class Workers(Protocol):
    """The driver's view of the evaluators and learners, wherever they run.

        results = w.evaluate(it, pairs, request)  # E-step: score pairs on the current policies
                                                  # (request: what to play, from the scoring rule)
        trained = w.train(it, plan, policies)     # M-step: those policies (None: all), concurrently
        states  = w.get_states()                  # for checkpoints
    """

    def evaluate(self, iteration: int, pairs: list[tuple[int, int]],
                 request: EvalRequest | None = None) -> list[EvalResult]: ...

    def train(self, iteration: int, plan: Plan, policies: list[int] | None = None) -> list[TrainResult]: ...

    def get_states(self) -> list[PolicyState]: ...

    def set_states(self, states: list[PolicyState]) -> None: ...


class Observer(Protocol):
    """Where the loop reports; the observation layer writes it to disk and the console. An E-step
    rule's own metrics (em/rules.py: its records) come through `record`."""

    def e_step(self, iteration: int, loop: LoopState, returns: np.ndarray, assignment: np.ndarray,
               wall_s: float, cost: EvalCost) -> None: ...

    def record(self, iteration: int, loop: LoopState, key: str, value: np.ndarray | float) -> None: ...

    def m_step(self, iteration: int, loop: LoopState, results: list[TrainResult], wall_s: float) -> None: ...

    def checkpoint(self, loop: LoopState, states: list[PolicyState]) -> None: ...

    def finish(self, summary: dict) -> None: ...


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

    def _e_step(self, iteration: int, loop: LoopState) -> tuple[np.ndarray, np.ndarray, Plan]:
        """Score, assign, report; returns (returns, assignment, the M-step's plan)."""
        start = time.perf_counter()
        scores = self.rules.scoring.score(self.strategy.pairs(), self.n_policies, len(self.task_names),
                                          lambda pairs, request: self.workers.evaluate(iteration, pairs, request))
        assignment = self.strategy.assign(scores.candidates)
        self.strategy.observe(scores.returns, assignment)
        loop.eval_steps += scores.cost.spent
        loop.eval_steps_full += scores.cost.full
        loop.returns.append(scores.returns)
        loop.assignments.append(assignment)
        self.observer.e_step(iteration, loop, scores.returns, assignment, time.perf_counter() - start, scores.cost)
        plan, records = self.rules.planning.plan(scores.returns, assignment)
        for key, value in records.items():
            self.observer.record(iteration, loop, key, value)
        return scores.returns, assignment, plan

    def run(self, loop: LoopState | None = None) -> dict:
        """Run to the end (from `loop`, a resumed state, if given) and return the summary."""
        loop = loop or LoopState()
        self.strategy.restore(loop.assignments, loop.returns)     # a strategy's state after the E-steps done
        session_start = time.perf_counter()
        wall_before = loop.wall_time_s
        iterations = self.cfg.em.iterations
        every = self.cfg.observe.checkpoint_every
        while loop.iteration < iterations:
            it = loop.iteration
            _, _, plan = self._e_step(it, loop)
            start = time.perf_counter()
            # the strategy's live policies train (None: all)
            trained = self.workers.train(it, plan, self.strategy.live_policies())
            loop.env_steps += sum(r.env_steps for r in trained)
            loop.iteration = it + 1
            loop.wall_time_s = wall_before + time.perf_counter() - session_start
            self.observer.m_step(it, loop, trained, time.perf_counter() - start)
            if loop.iteration % every == 0 or loop.iteration == iterations:
                self.observer.checkpoint(loop, self.workers.get_states())
        returns, assignment, _ = self._e_step(iterations, loop)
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
        }
