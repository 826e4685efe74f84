"""The E-step's rules, chosen once from the `em` section and then called blind by the driver.

    rules = build_rules(cfg.em, n_tasks, seed)
    scores = rules.scoring.score(rules.strategy.pairs(), n_policies, n_tasks, play)   # full or racing
    assignment = rules.strategy.assign(scores.candidates)                              # EM, SP, PPT, random, auto
    plan, records = rules.planning.plan(scores.returns, assignment)                    # hard or soft

`play(pairs, request)` scores pairs on the workers (types.EvalRequest says what to play). A rule's
metrics come back as `records` (key -> value) for the observer's one generic path, so an option adds
no method anywhere else. Numpy only.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Protocol

import numpy as np

from emcluster_dist import seeding
from emcluster_dist.em.auto_n import schedule
from emcluster_dist.em.grow import schedule as grow_schedule
from emcluster_dist.em.e_step import live_policies
from emcluster_dist.em.racing import Race, can_save, episodes_needed
from emcluster_dist.em.soft import policy_task_probs, soft_weights
from emcluster_dist.em.strategies import AutoEMStrategy, GrowStrategy, Strategy, make_strategy
from emcluster_dist.types import EvalCost, EvalRequest, EvalResult, Plan

if TYPE_CHECKING:
    from emcluster_dist.config import EMConfig

__all__ = ["Rules", "Scores", "build_rules", "build_strategy", "full_request", "held_out_pairs", "held_out_request",
           "live_policies",
           "policies_of", "returns_matrix", "warnings"]

Play = Callable[[list[tuple[int, int]], EvalRequest], list[EvalResult]]


def returns_matrix(results: list[EvalResult], n_policies: int, n_tasks: int) -> np.ndarray:
    """(n_policies, n_tasks) mean returns; pairs not evaluated are NaN."""
    m = np.full((n_policies, n_tasks), np.nan)
    for r in results:
        m[r.policy, r.task] = r.mean_return
    return m


@dataclass(frozen=True)
class Scores:
    """An E-step's scores: `returns` reported, `candidates` the ones the assignment chooses among
    (NaN where a pair may not win: a racing E-step's dropped pairs), `cost` its evaluation steps."""

    returns: np.ndarray
    candidates: np.ndarray
    cost: EvalCost


class Scoring(Protocol):
    def score(self, pairs: list[tuple[int, int]], n_policies: int, n_tasks: int, play: Play) -> Scores: ...


class Planning(Protocol):
    def plan(self, returns: np.ndarray, assignment: np.ndarray) -> tuple[Plan, dict[str, np.ndarray]]: ...


def full_request(em: "EMConfig") -> EvalRequest:
    """The full E-step's request: em.eval_episodes per pair, or whole episodes up to em.eval_steps."""
    return EvalRequest(em.eval_episodes, em.eval_steps)


def held_out_request(em: "EMConfig") -> EvalRequest:
    """The held-out score's request: the full E-step's budget on start states and action draws of
    streams of their own, played at iteration 0, so every strategy of a seed meets the same states;
    em.held_out_episodes sets its episodes (with a step budget: the fewest whole episodes a pair plays)."""
    extra = em.held_out_episodes
    if em.eval_steps is None:
        return EvalRequest(extra or em.eval_episodes, None, stream="held_out", start_stream="held_out_start")
    return EvalRequest(em.eval_episodes, em.eval_steps, stream="held_out", start_stream="held_out_start",
                       min_episodes=extra or 0)


def held_out_pairs(assignment: np.ndarray) -> list[tuple[int, int]]:
    """Each task with the policy the final assignment gives it, by policy (the workers' batches)."""
    return sorted((int(p), t) for t, p in enumerate(np.asarray(assignment)))


class FullScoring:
    """The paper's E-step: every pair plays the whole budget."""

    def __init__(self, em: "EMConfig"):
        self.request = full_request(em)

    def score(self, pairs, n_policies, n_tasks, play) -> Scores:
        results = play(pairs, self.request)
        returns = returns_matrix(results, n_policies, n_tasks)
        spent = sum(r.steps for r in results)
        return Scores(returns, returns, EvalCost(spent, spent))


class RacingScoring:
    """em.e_step racing (em/racing.py): policies that left a task's race keep the score of the episodes
    they played but are not candidates for it."""

    def __init__(self, em: "EMConfig"):
        self.em = em

    def score(self, pairs, n_policies, n_tasks, play) -> Scores:
        e = self.em
        race = Race(pairs, n_policies, n_tasks, episodes=None if e.eval_steps is not None else e.eval_episodes,
                    step_budget=e.eval_steps, round_episodes=e.racing_round, round_share=e.racing_share,
                    confidence=e.racing_confidence, margin=e.racing_margin)
        race.run(play)
        returns = returns_matrix(race.results(), n_policies, n_tasks)
        return Scores(returns, np.where(race.alive, returns, np.nan), EvalCost(race.spent, race.full_steps()))


class HardPlanning:
    """The paper's M-step: each policy trains on the tasks it wins."""

    def __init__(self, em: "EMConfig"):
        pass

    def plan(self, returns, assignment):
        return Plan(assignment), {}


class SoftPlanning:
    """em.assignment soft (em/soft.py): each policy samples every task by the task's weight on it."""

    def __init__(self, em: "EMConfig"):
        self.temperature = em.soft_temperature

    def plan(self, returns, assignment):
        weights = soft_weights(returns, self.temperature)
        return Plan(assignment, policy_task_probs(weights)), {"em/weight": weights}


SCORING = {"full": FullScoring, "racing": RacingScoring}
PLANNING = {"hard": HardPlanning, "soft": SoftPlanning}


def policies_of(em: "EMConfig", n_tasks: int) -> int:
    """The policies (learners) a run holds: one for single, one per task for per_task, max_policies with
    n_policies auto, max_policies + 1 with grow (a split on trial holds its parent beside its two
    children), else n_policies (the strategy's own `n_policies`)."""
    if em.strategy == "single":
        return 1
    if em.strategy == "per_task":
        return n_tasks
    if em.n_policies == "grow":
        return em.max_policies + 1         # one slot more: a split on trial holds its parent and two children
    return em.max_policies if em.n_policies == "auto" else em.n_policies


def trainable_tasks(em: "EMConfig", n_tasks: int, policy: int) -> list[int]:
    """The tasks `policy` can ever be given: its own under per_task, any task otherwise (what its
    per-task heads and replay rings can come to hold)."""
    return [policy] if em.strategy == "per_task" else list(range(n_tasks))


def build_strategy(em: "EMConfig", n_tasks: int, seed: int) -> Strategy:
    if em.n_policies == "auto":
        return AutoEMStrategy(em.max_policies, n_tasks, em.auto_tolerance, *schedule(em))
    if em.n_policies == "grow":
        return GrowStrategy(em.max_policies + 1, n_tasks, *grow_schedule(em), em.split_gain, em.auto_tolerance,
                            em.iterations)
    return make_strategy(em.strategy, em.n_policies, n_tasks, seeding.rng(seed, "strategy"))


@dataclass
class Rules:
    """The E-step's three rules, built once."""

    strategy: Strategy
    scoring: Scoring
    planning: Planning


def build_rules(em: "EMConfig", n_tasks: int, seed: int) -> Rules:
    return Rules(build_strategy(em, n_tasks, seed), SCORING[em.e_step](em), PLANNING[em.assignment](em))


def warnings(em: "EMConfig") -> list[str]:
    """What a run of these settings should be told at its start (one line each)."""
    out = []
    if em.e_step == "racing" and em.eval_steps is None and not can_save(em.eval_episodes, em.racing_round,
                                                                          em.racing_confidence):
        need = episodes_needed(em.eval_episodes, em.racing_round, em.racing_confidence)
        out.append(f"em.e_step racing: with {em.eval_episodes} episodes per pair in rounds of {em.racing_round}, "
                   f"no policy can leave a race before the last round at racing_confidence {em.racing_confidence} "
                   f"(the sign test needs {need} paired episodes); every E-step plays in full")
    return out
