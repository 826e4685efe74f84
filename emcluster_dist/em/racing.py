"""A racing E-step (numpy only): stop scoring a policy on a task once it is confidently worse there
than the task's leader (em.e_step: racing; beyond the paper).

Per task, the candidate policies play rounds of episodes (`em.racing_round` episodes per pair, or
with a step budget `em.racing_share` of `em.eval_steps` per round). Episode j of a task starts from
the same state for every policy (common random numbers, evaluator.start_seed), so episode j's
returns form a pair between any two policies. After each round:

- the paired episodes are the ones every alive candidate has a (complete) return for;
- the leader is the alive policy with the highest mean over the paired episodes (ties to the
  lowest index, as `assign`);
- an alive policy p leaves the race when the paired differences d_j = R_leader,j - R_p,j over
  those m episodes, less the margin `margin` x |the leader's mean|, pass two one-sided tests at
  the round's confidence c:
  - the paired t-test: mean(d) - t * sd(d) / sqrt(m) > 0, t the Student t quantile of c with
    m - 1 degrees of freedom, sd with ddof 1 (with sd = 0: mean(d) > 0);
  - the sign test: with w of the m' nonzero differences positive, P(Binomial(m', 1/2) >= w)
    <= 1 - c. Returns across start states are far from normal (an easy start state gives every
    policy nearly the same return), and two or three paired episodes can show a small sd by
    chance; the sign test assumes nothing about their distribution;
- the tests run after every round but the last, so a pair is tested up to L = rounds - 1 times:
  each round tests at c = 1 - (1 - `confidence`) / L (Bonferroni over the rounds), and a policy as
  good as the leader leaves a task's race with probability at most 1 - `confidence`, not at each
  round. So at 0.95 with 20 episodes in rounds of 2 (L = 9, c = 0.9944) a policy leaves after 8
  one-signed paired episodes at the earliest (1/2^8 = 0.0039), and with 5 episodes never. No
  round before that could drop anyone, so with `episodes` the first round plays those 8 at once
  (then rounds of 2: 7 rounds, not 10; L stays 9, which only makes the tests stricter). Fewer
  rounds are fewer calls to the evaluators and bigger batches;
- the margin: a policy within `margin` of the leader's |mean| stays in the race however sure the
  tests are, so near-ties are decided as the full E-step decides them, on every episode. On the
  reduced pendulum the full E-step's best two policies on a task are often within 1% of each
  other; replayed on its re-scored E-steps, the margin alone kept 15 of the 18 decisions the
  uncorrected rule got wrong (docs/results.md);
- a task's race ends when one policy is left or the whole budget is spent.

The assignment is then the argmax over each task's remaining policies of their mean return, the
full E-step's score: where no policy left a task's race, every policy played the full E-step's
episodes from the same start states (the rounds draw their own actions: a deterministic greedy
policy, TD3's, plays the same episodes; a greedy tie-break or IQN's evaluation epsilon may not).
A policy that left keeps the mean of the episodes it played (reported, never assigned).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from emcluster_dist.types import EvalRequest, EvalResult


def t_quantile(p: float, dof: int) -> float:
    """The `p` quantile (p > 0.5) of Student's t with `dof` >= 1 degrees of freedom: bisection on the
    exact closed-form distribution function for integer degrees of freedom."""
    if not 0.5 < p < 1.0 or dof < 1:
        raise ValueError(f"t_quantile needs 0.5 < p < 1 and dof >= 1, got p={p}, dof={dof}")
    lo, hi = 0.0, 1.0
    while _t_cdf(hi, dof) < p:
        hi *= 2.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _t_cdf(mid, dof) < p else (lo, mid)
    return 0.5 * (lo + hi)


def _t_cdf(t: float, dof: int) -> float:
    """P(T <= t) for t >= 0: the finite series for P(|T| < t) with theta = atan(t / sqrt(dof))."""
    theta = math.atan(t / math.sqrt(dof))
    c2 = math.cos(theta) ** 2
    if dof % 2:                        # odd: (2/pi)(theta + sin cos (1 + 2/3 c2 + 2*4/(3*5) c2^2 + ...))
        term, total = 1.0, 1.0 if dof > 1 else 0.0
        for k in range(1, (dof - 1) // 2):
            term *= c2 * (2 * k) / (2 * k + 1)
            total += term
        inside = 2.0 / math.pi * (theta + math.sin(theta) * math.cos(theta) * total)
    else:                              # even: sin (1 + 1/2 c2 + 1*3/(2*4) c2^2 + ...)
        term, total = 1.0, 1.0
        for k in range(1, dof // 2):
            term *= c2 * (2 * k - 1) / (2 * k)
            total += term
        inside = math.sin(theta) * total
    return 0.5 * (1.0 + inside)


def paired(returns: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """The episodes (columns) every alive policy has a complete return for (NaN: not played or cut)."""
    returns = np.asarray(returns, dtype=float)
    done = ~np.isnan(returns[np.asarray(alive, dtype=bool)])
    return done.all(axis=0) if done.size else np.zeros(returns.shape[1], bool)


def leader(returns: np.ndarray, alive: np.ndarray) -> int:
    """The alive policy with the highest mean over the paired episodes (ties to the lowest index)."""
    returns = np.asarray(returns, dtype=float)
    alive = np.asarray(alive, dtype=bool)
    cols = paired(returns, alive)
    means = returns[:, cols].mean(axis=1) if cols.any() else np.zeros(len(alive))
    return int(np.argmax(np.where(alive, means, -np.inf)))


def sign_p_value(d: np.ndarray) -> float:
    """One-sided sign test of paired differences `d`: P(Binomial(m', 1/2) >= w), w of the m' nonzero
    differences positive (1 if none is nonzero)."""
    nonzero = d[d != 0]
    n, w = len(nonzero), int((nonzero > 0).sum())
    return sum(math.comb(n, k) for k in range(w, n + 1)) / 2 ** n if n else 1.0


def episodes_to_leave(confidence: float) -> int:
    """The fewest paired episodes after which the sign test can drop a policy: 1/2^m <= 1 - confidence."""
    return max(2, math.ceil(math.log2(1.0 / (1.0 - confidence)) - 1e-12))


def round_confidence(confidence: float, tested: int) -> float:
    """The confidence each round's tests run at: `confidence` Bonferroni-split over the `tested`
    rounds (all but the last of a race in plain rounds: the last round's scores are final)."""
    return 1.0 - (1.0 - confidence) / max(1, tested)


def rounds_tested(episodes: int, round_episodes: int) -> int:
    """L: the rounds a race of `episodes` per pair in plain rounds of `round_episodes` tests."""
    return max(1, math.ceil(episodes / round_episodes) - 1)


def episodes_needed(episodes: int, round_episodes: int, confidence: float) -> int:
    """The fewest paired episodes after which a race of `episodes` per pair in rounds of
    `round_episodes` can drop a policy: the sign test's minimum at each round's confidence."""
    return episodes_to_leave(round_confidence(confidence, rounds_tested(episodes, round_episodes)))


def can_save(episodes: int, round_episodes: int, confidence: float) -> bool:
    """Whether, with `episodes` per pair in rounds of `round_episodes`, a policy can leave a race
    before the last round (the tests run after each round, on the episodes played so far)."""
    need = episodes_needed(episodes, round_episodes, confidence)
    return any(m >= need for m in range(round_episodes, episodes, round_episodes))


def eliminate(returns: np.ndarray, alive: np.ndarray, confidence: float, min_episodes: int = 2,
              margin: float = 0.0) -> np.ndarray:
    """The policies still in the race after this round: `returns` (n_policies, episodes) of one task,
    episode j paired across policies, NaN where not played; `alive` the candidates before;
    `confidence` this round's (`round_confidence`); `margin` the share of the leader's |mean| a
    policy must be below it by."""
    returns = np.asarray(returns, dtype=float)
    alive = np.asarray(alive, dtype=bool).copy()
    if alive.sum() <= 1:
        return alive
    cols = paired(returns, alive)
    m = int(cols.sum())
    if m < max(2, min_episodes):
        return alive
    best = leader(returns, alive)
    t = t_quantile(confidence, m - 1)
    gap = margin * abs(float(returns[best, cols].mean()))
    for p in np.flatnonzero(alive):
        if p == best:
            continue
        d = returns[best, cols] - returns[p, cols] - gap
        sd = float(d.std(ddof=1))
        mean = float(d.mean())
        t_test = (sd == 0.0 and mean > 0.0) or (sd > 0.0 and mean - t * sd / math.sqrt(m) > 0.0)
        if t_test and sign_p_value(d) <= 1.0 - confidence:
            alive[p] = False
    return alive


@dataclass
class _PairScore:
    returns: list[float]         # per episode, NaN for a cut one
    steps: int = 0
    skipped: int = 0


class Race:
    """One racing E-step's rounds and eliminations; the driver plays each round on its workers:

        race = Race(pairs, n_policies, n_tasks, episodes=3, step_budget=None, round_episodes=2,
                    round_share=0.125, confidence=0.95, margin=0.01)
        race.run(lambda pairs, rnd: workers.evaluate(iteration, pairs, rnd))   # next_round, add, ...
        results, alive = race.results(), race.alive        # alive: (n_policies, n_tasks), still racing

    With `episodes` per pair, round 0 plays the first `first_episodes` (the fewest after which the
    sign test can drop a policy, at least `round_episodes`) and each later round the next
    `round_episodes`, of every pair still racing; with `step_budget`, round r plays each pair on
    until it has spent ceil((r + 1) * round_share * step_budget) steps (whole episodes, as the full budget counts them:
    a pair that races to the end plays exactly the full E-step's episodes).
    """

    def __init__(self, pairs: list[tuple[int, int]], n_policies: int, n_tasks: int, *, episodes: int | None,
                 step_budget: int | None, round_episodes: int, round_share: float, confidence: float,
                 margin: float = 0.0, min_episodes: int = 2):
        if (episodes is None) == (step_budget is None):
            raise ValueError("a race has episodes per pair or a step budget, not both")
        self.pairs = [(int(p), int(t)) for p, t in pairs]
        self.episodes, self.step_budget = episodes, step_budget
        self.round_episodes, self.round_share = round_episodes, round_share
        self.confidence, self.margin, self.min_episodes = confidence, margin, min_episodes
        self.n_policies, self.n_tasks = n_policies, n_tasks
        self.alive = np.zeros((n_policies, n_tasks), bool)
        for p, t in self.pairs:
            self.alive[p, t] = True
        self.scores = {pair: _PairScore([]) for pair in self.pairs}
        self.round = 0

    @property
    def tested_rounds(self) -> int:
        """L: the rounds the Bonferroni split counts, those a race in plain rounds of `round_episodes`
        (or `round_share`) would test: all but the last."""
        if self.episodes is not None:
            return rounds_tested(self.episodes, self.round_episodes)
        return max(1, self.rounds - 1)

    @property
    def level(self) -> float:
        """The confidence each round's tests run at."""
        return round_confidence(self.confidence, self.tested_rounds)

    @property
    def first_episodes(self) -> int:
        """With `episodes`: what round 0 plays, the fewest paired episodes the sign test can drop a
        policy after (rounds before it would test for nothing), at least `round_episodes`."""
        return min(self.episodes, max(self.round_episodes,
                                      episodes_needed(self.episodes, self.round_episodes, self.confidence)))

    @property
    def rounds(self) -> int:
        """How many rounds the whole budget takes."""
        if self.episodes is not None:
            return 1 + math.ceil((self.episodes - self.first_episodes) / self.round_episodes)
        return math.ceil(1.0 / self.round_share - 1e-9)

    def _racing(self, t: int) -> bool:
        """A task's race goes on while two candidates are left (round 0 scores every pair)."""
        return self.round == 0 or self.alive[:, t].sum() > 1

    def next_round(self) -> tuple[list[tuple[int, int]], EvalRequest] | None:
        """The pairs to play next and how, or None when every race is over."""
        while self.round < self.rounds:
            r = self.round
            racing = [(p, t) for p, t in self.pairs if self.alive[p, t] and self._racing(t)]
            if self.episodes is not None:
                lo = 0 if r == 0 else self.first_episodes + (r - 1) * self.round_episodes
                hi = self.first_episodes if r == 0 else min(self.episodes, lo + self.round_episodes)
                todo = racing
                rnd = EvalRequest(hi - lo, None, {pair: lo for pair in todo}, "eval_race", (r,))
            else:
                target = self.step_budget if r == self.rounds - 1 else \
                    min(self.step_budget, math.ceil((r + 1) * self.round_share * self.step_budget))
                todo = [pair for pair in racing if self.scores[pair].steps < target]
                rnd = EvalRequest(None, {pair: target - self.scores[pair].steps for pair in todo},
                                  {pair: len(self.scores[pair].returns) for pair in todo}, "eval_race", (r,))
            if todo:
                return todo, rnd
            self.round += 1           # nothing to play in this round (every racing pair is past its target)
        return None

    def run(self, play: Callable[[list[tuple[int, int]], EvalRequest], list[EvalResult]]) -> None:
        """Every round to the end: `play(pairs, round)` scores each round `next_round` names."""
        while (request := self.next_round()) is not None:
            self.add(play(*request))

    def add(self, results: list[EvalResult]) -> None:
        """The round's results (every pair `next_round` named); then the eliminations."""
        for res in results:
            score = self.scores[(res.policy, res.task)]
            score.returns += list(res.episode_returns)
            score.steps += res.steps
            score.skipped += res.skipped
        level = self.level
        for t in range(self.n_tasks):
            if self.alive[:, t].sum() > 1:
                self.alive[:, t] = eliminate(self._table(t), self.alive[:, t], level, self.min_episodes, self.margin)
        self.round += 1

    def _table(self, t: int) -> np.ndarray:
        """(n_policies, episodes) returns on task t, NaN where not played or cut."""
        width = max((len(s.returns) for (p, tt), s in self.scores.items() if tt == t), default=0)
        table = np.full((self.n_policies, width), np.nan)
        for (p, tt), s in self.scores.items():
            if tt == t:
                table[p, :len(s.returns)] = s.returns
        return table

    def results(self) -> list[EvalResult]:
        """Each pair's score over the episodes it played (a complete episode's mean; -inf if none)."""
        out = []
        for (p, t), s in self.scores.items():
            done = [r for r in s.returns if not math.isnan(r)]
            mean = sum(done) / len(done) if done else -math.inf
            out.append(EvalResult(p, t, mean, len(s.returns), s.steps, s.skipped, tuple(s.returns)))
        return out

    @property
    def spent(self) -> int:
        """Evaluation steps played so far."""
        return sum(s.steps for s in self.scores.values())

    def full_steps(self) -> int:
        """The full E-step's evaluation steps, estimated: a pair that left the race is counted at the
        mean length of the episodes it played times `episodes` (at least what it played), or at the
        step budget."""
        total = 0
        for pair, s in self.scores.items():
            played = len(s.returns)
            if self.episodes is not None:
                total += s.steps if played >= self.episodes or not played else \
                    max(s.steps, round(s.steps * self.episodes / played))
            else:
                total += max(s.steps, self.step_budget)
        return total
