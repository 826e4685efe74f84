"""The E/M loop, written against the workers' and the observer's interfaces.

Nothing here knows about Ray or files: `Workers` is implemented by the Ray
runtime (actors) and by an in-process runtime (tests); `Observer` by the
observation layer (TensorBoard, Parquet, checkpoints, console).
"""
from __future__ import annotations

import time
from typing import Protocol

import numpy as np

from emcluster_dist import seeding
from emcluster_dist.config import Config, auto_schedule
from emcluster_dist.em import make_strategy
from emcluster_dist.em.e_step import live_policies
from emcluster_dist.em.racing import Race
from emcluster_dist.em.soft import policy_task_probs, soft_weights
from emcluster_dist.em.strategies import AutoEMStrategy, Strategy
from emcluster_dist.types import EvalCost, EvalResult, EvalRound, LoopState, PolicyState, TrainResult


class Workers(Protocol):
    """The driver's view of the evaluators and learners, wherever they run.

        results = w.evaluate(it, pairs)          # E-step on the current policies (with a racing
                                                 # round, EvalRound, that round's episodes only)
        trained = w.train(it, plan)              # M-step: every policy, concurrently (plan: the assignment,
                                                 # or soft task probabilities, em.assignment)
        states  = w.get_states()                 # for checkpoints
    """

    def evaluate(self, iteration: int, pairs: list[tuple[int, int]],
                 race: EvalRound | None = None) -> list[EvalResult]: ...

    def train(self, iteration: int, plan: np.ndarray, policies: list[int] | None = None) -> list[TrainResult]: ...

    def get_states(self) -> list[PolicyState]: ...

    def set_states(self, states: list[PolicyState]) -> None: ...


class Observer(Protocol):
    """Where the loop reports; the observation layer writes it to disk and the console."""

    def e_step(self, iteration: int, loop: LoopState, returns: np.ndarray, assignment: np.ndarray,
               wall_s: float, cost: EvalCost) -> None: ...

    def soft_weights(self, iteration: int, loop: LoopState, weights: np.ndarray) -> None: ...

    def m_step(self, iteration: int, loop: LoopState, results: list[TrainResult], wall_s: float) -> None: ...

    def checkpoint(self, loop: LoopState, states: list[PolicyState]) -> None: ...

    def finish(self, summary: dict) -> None: ...


def returns_matrix(results: list[EvalResult], n_policies: int, n_tasks: int) -> np.ndarray:
    """(n_policies, n_tasks) mean returns; pairs not evaluated are NaN."""
    m = np.full((n_policies, n_tasks), np.nan)
    for r in results:
        m[r.policy, r.task] = r.mean_return
    return m


def build_strategy(cfg: Config, n_tasks: int) -> Strategy:
    e = cfg.em
    if e.n_policies == "auto":
        return AutoEMStrategy(e.max_policies, n_tasks, e.auto_tolerance, *auto_schedule(e))
    return make_strategy(e.strategy, e.n_policies, n_tasks, seeding.rng(cfg.seed, "strategy"))


class Driver:
    """Runs iterations `loop.iteration .. em.iterations - 1`, then a final E-step.

    Each iteration: E-step (score the strategy's pairs, assign), M-step (every
    policy trains T_M steps on its tasks), checkpoint when due. The first
    E-step scores the untrained policies, as in the paper's Algorithm 1.
    """

    def __init__(self, cfg: Config, task_names: tuple[str, ...], workers: Workers, observer: Observer):
        self.cfg, self.task_names = cfg, task_names
        self.workers, self.observer = workers, observer
        self.strategy = build_strategy(cfg, len(task_names))

    @property
    def n_policies(self) -> int:
        return self.strategy.n_policies

    def _e_step(self, iteration: int, loop: LoopState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Score, assign, report; returns (returns, assignment, the M-step's plan): the plan is the
        assignment, or with soft assignments each policy's task probabilities (em/soft.py)."""
        start = time.perf_counter()
        returns, candidates, cost = self._score(iteration, self.strategy.pairs())
        assignment = self.strategy.assign(candidates)
        self.strategy.observe(returns, assignment)
        loop.eval_steps += cost.spent
        loop.eval_steps_full += cost.full
        loop.returns.append(returns)
        loop.assignments.append(assignment)
        self.observer.e_step(iteration, loop, returns, assignment, time.perf_counter() - start, cost)
        if self.cfg.em.assignment != "soft":
            return returns, assignment, assignment
        weights = soft_weights(returns, self.cfg.em.soft_temperature)
        self.observer.soft_weights(iteration, loop, weights)
        return returns, assignment, policy_task_probs(weights)

    def _score(self, iteration: int, pairs: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray, EvalCost]:
        """(the scores, the scores the assignment chooses among, the evaluation steps): with em.e_step
        racing, policies that left a task's race keep the score of the episodes they played but are
        not candidates for it (NaN in the second matrix)."""
        shape = (self.n_policies, len(self.task_names))
        e = self.cfg.em
        if e.e_step != "racing":
            results = self.workers.evaluate(iteration, pairs)
            returns = returns_matrix(results, *shape)
            spent = sum(r.steps for r in results)
            return returns, returns, EvalCost(spent, spent)
        race = Race(pairs, *shape, episodes=None if e.eval_steps is not None else e.eval_episodes,
                    step_budget=e.eval_steps, round_episodes=e.racing_round, round_share=e.racing_share,
                    confidence=e.racing_confidence, margin=e.racing_margin)
        race.run(lambda todo, rnd: self.workers.evaluate(iteration, todo, rnd))
        returns = returns_matrix(race.results(), *shape)
        return returns, np.where(race.alive, returns, np.nan), EvalCost(race.spent, race.full_steps())

    def run(self, loop: LoopState | None = None) -> dict:
        """Run to the end (from `loop`, a resumed state, if given) and return the summary."""
        loop = loop or LoopState()
        self.strategy.restore(loop.assignments, loop.returns)     # em.n_policies auto: the state after the E-steps done
        session_start = time.perf_counter()
        wall_before = loop.wall_time_s
        iterations = self.cfg.em.iterations
        every = self.cfg.observe.checkpoint_every
        while loop.iteration < iterations:
            it = loop.iteration
            _, _, plan = self._e_step(it, loop)
            start = time.perf_counter()
            # retired policies (em.n_policies auto) get no M-step
            trained = self.workers.train(it, plan, self.strategy.live_policies())
            loop.env_steps += sum(r.env_steps for r in trained)
            loop.iteration = it + 1
            loop.wall_time_s = wall_before + time.perf_counter() - session_start
            self.observer.m_step(it, loop, trained, time.perf_counter() - start)
            if loop.iteration % every == 0 or loop.iteration == iterations:
                self.observer.checkpoint(loop, self.workers.get_states())
        returns, assignment, _ = self._e_step(iterations, loop)
        loop.wall_time_s = wall_before + time.perf_counter() - session_start
        summary = self.summary(loop, returns, assignment)
        self.observer.finish(summary)
        return summary

    def summary(self, loop: LoopState, returns: np.ndarray, assignment: np.ndarray) -> dict:
        """The run's result: the final assignment and the assigned policy's return per task."""
        n_tasks = len(self.task_names)
        assigned = returns[assignment, np.arange(n_tasks)]
        clusters = [[self.task_names[t] for t in np.flatnonzero(assignment == p)] for p in range(self.n_policies)]
        return {
            "tasks": list(self.task_names),
            "assignment": [int(a) for a in assignment],
            "returns": [float(r) for r in assigned],
            "mean_return": float(np.mean(assigned)),
            "clusters": clusters,
            "strategy": self.cfg.em.strategy,
            "n_policies": self.n_policies,
            "live_policies": live_policies(returns),
            "iterations": self.cfg.em.iterations,
            "env_steps": int(loop.env_steps),
            "eval_steps": int(loop.eval_steps),
            "eval_saved_share": EvalCost(loop.eval_steps, loop.eval_steps_full).saved,
            "wall_time_s": float(loop.wall_time_s),
        }
