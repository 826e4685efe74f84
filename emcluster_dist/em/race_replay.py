"""Racing rules replayed on full E-steps (numpy only; `emcluster analyse racing`).

A racing rule is judged by how often it assigns a task as the full E-step would and by the
episodes it plays. Playing it inside runs mixes the two up: once one decision differs, the runs'
training parts and every later E-step differs too. Instead, every policy of finished runs is
re-scored from its checkpoints on the full budget (`episodes` per pair from the E-step's start
states, evaluator.start_seed: the episodes a race would play, in the order it plays them), and each
rule is raced on those tables: a race of a task is one lookup of the episodes its rounds ask for.

The rules differ from the shipped one (em/racing.py) in two switches: `bonferroni` (each round
tests at 1 - (1 - confidence) / L, or at `confidence` itself, the first version's) and `margin`
(a policy within that share of the leader's |mean| stays).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from emcluster_dist.em.racing import Race, episodes_to_leave
from emcluster_dist.types import EvalRequest, EvalResult


@dataclass(frozen=True)
class Rule:
    name: str
    bonferroni: bool
    margin: float


RULES = (Rule("each round at the confidence, no margin (the first version)", False, 0.0),
         Rule("Bonferroni over the rounds", True, 0.0),
         Rule("margin 1%, no correction", False, 0.01),
         Rule("both (the shipped rule)", True, 0.01))


class _Uncorrected(Race):
    """A race whose every round tests at the confidence itself (no Bonferroni split). Its first round
    plays the fewest whole rounds after which that level's sign test can act: the eliminations of
    plain rounds from the first episode on, as the first version played them."""

    @property
    def level(self) -> float:
        return self.confidence

    @property
    def first_episodes(self) -> int:
        k = self.round_episodes
        return min(self.episodes, max(k, -(-episodes_to_leave(self.confidence) // k) * k))


def full_assignment(table: np.ndarray) -> np.ndarray:
    """The full E-step's choice per task of `table` (n_policies, n_tasks, episodes), NaN rows for
    policies not scored: the highest mean, ties to the lowest index (em/strategies.py's argmax)."""
    played = (~np.isnan(table)).sum(axis=2)
    means = np.where(played > 0, np.nansum(table, axis=2) / np.maximum(played, 1), -np.inf)
    return np.argmax(means, axis=0)


def race(table: np.ndarray, rule: Rule, round_episodes: int, confidence: float) -> tuple[np.ndarray, int]:
    """`rule` raced on `table` (n_policies, n_tasks, episodes; a policy's row all NaN where it was not
    scored): its choice per task and the episodes it played."""
    n_policies, n_tasks, episodes = table.shape
    pairs = [(p, t) for p in range(n_policies) for t in range(n_tasks) if not np.isnan(table[p, t]).all()]
    kind = Race if rule.bonferroni else _Uncorrected
    r = kind(pairs, n_policies, n_tasks, episodes=episodes, step_budget=None, round_episodes=round_episodes,
             round_share=1.0, confidence=confidence, margin=rule.margin)

    def play(todo: list[tuple[int, int]], request: EvalRequest) -> list[EvalResult]:
        out = []
        for p, t in todo:
            lo = request.first_episode((p, t))
            got = table[p, t, lo:lo + request.episodes]
            out.append(EvalResult(p, t, float(np.mean(got)), len(got), len(got), 0, tuple(map(float, got))))
        return out

    r.run(play)
    means = np.full((n_policies, n_tasks), -np.inf)
    for res in r.results():
        if r.alive[res.policy, res.task]:
            means[res.policy, res.task] = res.mean_return
    return np.argmax(means, axis=0), sum(len(s.returns) for s in r.scores.values())


@dataclass
class Tally:
    races: int = 0
    agreed: int = 0
    played: int = 0
    full: int = 0

    def add(self, table: np.ndarray, rule: Rule, round_episodes: int, confidence: float) -> None:
        chosen, played = race(table, rule, round_episodes, confidence)
        scored = ~np.isnan(table).all(axis=2)                        # (n_policies, n_tasks)
        self.races += table.shape[1]
        self.agreed += int((chosen == full_assignment(table)).sum())
        self.played += played
        self.full += int(scored.sum()) * table.shape[2]


def replay(tables: list[np.ndarray], round_episodes: int, confidence: float,
           rules: tuple[Rule, ...] = RULES) -> dict[str, Tally]:
    """Every rule on every table: races decided as the full E-step and episodes played."""
    out = {}
    for rule in rules:
        tally = out[rule.name] = Tally()
        for table in tables:
            tally.add(table, rule, round_episodes, confidence)
    return out
