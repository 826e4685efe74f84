"""Records shared by every layer: what is checkpointed or shipped between processes.

All records are plain dataclasses of numpy arrays, ints, floats and strings, so
that they cross process boundaries cheaply and are saved without pickle
(arrays to .npz, the rest to JSON).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class PolicyState:
    """Everything needed to rebuild one policy: parameters and counters.

    `arrays` holds parameters and optimizer state (a Q-table; network tensors
    as numpy); `counters` holds integers such as the policy's cumulative
    training steps, which drive exploration schedules.
    """

    arrays: dict[str, np.ndarray]
    counters: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class Transition:
    """One environment step of one policy on one task."""

    obs: object
    action: object
    reward: float
    next_obs: object
    terminated: bool
    truncated: bool
    task: int
    slot: int | None = None      # the environment of a batched player (TrainPlay with several); None: one

    def as_batch(self) -> "TransitionBatch":
        """This step as a one-row TransitionBatch (what a transition replay stores)."""
        return TransitionBatch(np.asarray(self.obs)[None], np.asarray(self.action)[None], np.array([self.reward]),
                               np.asarray(self.next_obs)[None], np.array([self.terminated]), np.array([self.task]))


@dataclass(frozen=True)
class EvalResult:
    """The E-step score of one (policy, task) pair: mean greedy return over `episodes`."""

    policy: int
    task: int
    mean_return: float
    episodes: int
    steps: int
    skipped: int = 0          # episodes cut by a non-finite reward or observation (faults.on_nonfinite=skip)
    episode_returns: tuple[float, ...] = ()     # per episode in order, NaN for a cut one (em.e_step racing pairs them)


@dataclass(frozen=True)
class EvalCost:
    """An E-step's evaluation steps: `spent`, and `full`, what the full E-step takes (a racing E-step's
    estimate, em/racing.py; equal to `spent` for a full one)."""

    spent: int
    full: int

    @property
    def saved(self) -> float:
        """The share of the full E-step's evaluation steps not played."""
        return 1.0 - self.spent / self.full if self.full > 0 else 0.0


@dataclass(frozen=True)
class EvalRequest:
    """What the evaluators play for each (policy, task) pair of one call: `episodes` greedy episodes, or
    with `steps` (one budget for all, or one per pair) whole episodes until that many steps. A pair's
    episodes are numbered on from `first[pair]` (None: from 0), so episode j starts from the same state
    whichever call plays it; each batch's action draws come from the stream `stream` at (iteration,
    policy, the batch's first task, *stream_index), and episode j of a task starts from the state the
    stream `start_stream` gives (iteration, task, j), the same for every policy. The E-step's scoring
    rule (em/rules.py) makes the requests: the full E-step one, a racing E-step one per round; the
    held-out score after the last E-step one of its own streams."""

    episodes: int | None
    steps: int | dict[tuple[int, int], int] | None = None
    first: dict[tuple[int, int], int] | None = None
    stream: str = "eval"
    stream_index: tuple[int, ...] = ()
    start_stream: str = "eval_start"
    min_episodes: int = 0
    """With `steps`: whole episodes go on past the budget until a pair has this many (the held-out score's em.held_out_episodes)."""

    def first_episode(self, pair: tuple[int, int]) -> int:
        return 0 if self.first is None else self.first[pair]

    def budget(self, policy: int, tasks: list[int]) -> int | list[int] | None:
        """The step budget of `policy` on each of `tasks` (one for all, one per task, or None)."""
        if isinstance(self.steps, dict):
            return [self.steps[(policy, t)] for t in tasks]
        return self.steps


@dataclass(frozen=True)
class Plan:
    """What the M-step trains on, from an E-step (em/rules.py): the hard `assignment` (a policy per
    task: each policy samples its tasks by em.task_sampling), or with soft assignments `probs`,
    (n_policies, n_tasks) task probabilities per policy (em/soft.py), the assignment only reported;
    `budgets`, a policy's env steps where they are not T_M (em.n_policies grow's trial children)."""

    assignment: np.ndarray
    probs: np.ndarray | None = None
    budgets: dict[int, int] | None = None      # env steps of a policy's M-step where not em.steps_per_m_step

    def budget(self, policy: int, default: int) -> int:
        return default if self.budgets is None else self.budgets.get(policy, default)

    @staticmethod
    def with_sets(assignment: np.ndarray, sets: dict[int, np.ndarray], n_policies: int,
                  budgets: dict[int, int] | None = None) -> "Plan":
        """`assignment` reported, and each policy of `sets` sampling its own tasks uniformly (the other
        policies their assigned tasks, or all tasks where they hold none, as the hard rule), for
        `budgets` env steps where given."""
        assignment = np.asarray(assignment)
        n_tasks = assignment.size
        probs = np.zeros((n_policies, n_tasks))
        for p in range(n_policies):
            tasks = np.asarray(sets[p]) if p in sets else np.flatnonzero(assignment == p)
            tasks = tasks if tasks.size else np.arange(n_tasks)
            probs[p, tasks] = 1.0 / tasks.size
        return Plan(assignment, probs, budgets)

    @staticmethod
    def of(plan: "Plan | np.ndarray") -> "Plan":
        """`plan`, or a hard plan of an assignment array (a policy index per task)."""
        return plan if isinstance(plan, Plan) else Plan(np.asarray(plan))


@dataclass(frozen=True)
class TrainResult:
    """What one learner reports after its M-step."""

    policy: int
    env_steps: int
    episodes: int
    mean_episode_return: float
    wall_s: float
    metrics: dict[str, float] = field(default_factory=dict)
    # the steps of a warm-up begun again at this M-step's start because the policy's replay was empty
    # though it had trained (replay.persist off: a resume, or its replay actor replaced); 0: none
    warmed_again: int = 0


@dataclass
class Collected:
    """What a collector actor reports after one round of play (runtime.collectors)."""

    steps: int                               # env steps played this round (skipped non-finite ones included)
    task_steps: list[tuple[int, int]]        # (task, steps) runs in the order played
    returns: list[float]                     # undiscounted returns of the episodes finished this round
    skipped: int                             # episodes cut at a non-finite step (skip mode)
    wall_s: float
    finished: bool                           # no episode left in progress (the collector's last round of an M-step)
    # runtime.collector_order fixed: the round's replay calls (runtime.replay_client.Tape), for the learner to make
    calls: list = field(default_factory=list)


class RunError(RuntimeError):
    """A run cannot go on; the message says what failed. The CLI prints it as one line."""

    exit_code = 1


class NonFinite(RunError):
    """A NaN or inf reward, observation or loss with faults.on_nonfinite=stop."""


@dataclass
class TransitionBatch:
    """Transitions as arrays (one row each): what replay stores and samples.

    `terminated` marks true ends (no bootstrap); a time-limit cut is not a termination.
    """

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    task: np.ndarray

    def __len__(self) -> int:
        return len(self.reward)


class UsageError(Exception):
    """A mistake in how the program was called (a flag's value, a missing argument); exit status 2."""


@dataclass
class LoopState:
    """The driver's progress, saved with every checkpoint.

    `iteration` is the next iteration to run; `returns` and `assignments` hold
    one entry per E-step done so far, in order.
    """

    iteration: int = 0
    env_steps: int = 0
    eval_steps: int = 0
    eval_steps_full: int = 0       # what full E-steps would have played (EvalCost.full): eval_steps without racing
    wall_time_s: float = 0.0
    returns: list[np.ndarray] = field(default_factory=list)
    assignments: list[np.ndarray] = field(default_factory=list)
    # how the run was made, for its summary: each resume ({"iteration", "exact", "why"}: the iteration it
    # went on from, whether it reproduces the uninterrupted run and, where not, why) and each warm-up
    # begun again ({"policy", "iteration", "steps"}: TrainResult.warmed_again)
    resumes: list[dict] = field(default_factory=list)
    warmed_again: list[dict] = field(default_factory=list)
