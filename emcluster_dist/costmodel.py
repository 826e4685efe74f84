"""A cost model of one E/M iteration, built from the rates `emcluster bench atari --rates FILE` measures.

docs/scaling.md explains it and gives its predictions for the paper's Atari job. It counts the work an
iteration has to do, as the code does it, and divides by measured rates:

- Episodes are played whole, so budgets overrun: the model assumes episodes of the task set's cap
  (untrained Atari agents often reach it) unless given a length (`Layout.episode_steps`).
- E-step: n x |T| pairs of `eval_steps` greedy steps (a pair plays ceil(eval_steps / length)
  episodes), cut into the work items the runtime makes
  (evaluator.work_items), each played by one evaluator at `eval_steps_per_s`; the E-step lasts as
  long as the busiest evaluator (items go to the least loaded one, longest first), and no less than
  all items' CPU time over the CPUs the evaluators have.
- M-step: each policy's T_M steps (each collector finishing its episode), played by its collectors at `collect_steps_per_s` each (or by the
  learner between its updates), and its updates (one every `update_period` steps after `min_replay`,
  counted exactly per iteration) at `updates_per_s`, each batch rebuilt and shipped by the replay
  actor in `sample_s` (prefetched while the learner trains: CPU time, not a wait); a policy's
  collectors and learner run side by side, so a policy takes the longer of the two, and the
  M-step the slowest policy, and no less than all actors' CPU time over the cluster's CPUs.
- em.schedule overlap: from the second iteration on, an iteration's E-step and M-step run side by
  side, so it takes the longer of the two, and no less than both halves' CPU time over the CPUs
  (evaluators and learners on separate CPUs or GPUs lose nothing to each other; on shared CPUs
  they do).
- Memory and the replay batches' traffic (`footprint`): each replay actor asks Ray for its
  ReplaySpec's bytes and shares a node with its learner (runtime/placement.py), so a node holds
  the replays of the policy groups placed on it, and an update batch crosses no network; apart
  (a replay on another node than its learner, as a placement without groups can put it), every
  batch would. The other traffic (collectors' rows, weights, evaluators' states) docs/scaling.md
  counts from the shapes shipped.

Arithmetic only (no Ray calls, nothing played); the work items come from the runtime's own
`evaluator.work_items`.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from emcluster_dist.config import Config
from emcluster_dist.em import policies_of


@dataclass
class Rates:
    """What `emcluster bench atari` measured, per actor (agent steps, not frames)."""

    config: str                    # the config the bench ran (its network size, batch, games)
    eval_steps_per_s: float        # (a) one batched evaluator actor
    raw_steps_per_s: float         # (c) one environment on one core, random actions
    collect_steps_per_s: float     # (d) one collector actor feeding a frame replay actor
    updates_per_s: float           # one IQN update on one CPU core, its batch at hand
    sample_s: float                # one batch from the frame replay actor: stacks rebuilt there, shipped
    cuda_updates_per_s: float | None = None
    rows_steps_per_s: dict[str, float] | None = None     # one evaluator by rows played together ("1", "2", ...)

    def eval_rate(self, rows: int) -> float:
        """Agent steps/s of one evaluator playing `rows` games together: measured at that count, else
        at the nearest one measured below it scaled by rows (no better per row than measured), else
        eval_steps_per_s (measured at the config's own batch)."""
        measured = {int(k): v for k, v in (self.rows_steps_per_s or {}).items()}
        if rows in measured:
            return measured[rows]
        below = [k for k in measured if k < rows]
        if below:
            k = max(below)
            return measured[k] * rows / k
        return self.eval_steps_per_s

    @classmethod
    def load(cls, path: str | Path) -> "Rates":
        return cls(**json.loads(Path(path).read_text()))


@dataclass
class Layout:
    """Where the actors run: `cpus` in the cluster, the evaluator, learner and collector actors."""

    cpus: float
    evaluators: int
    collectors_per_policy: int
    learner_updates_per_s: float     # per learner, on its device
    episode_steps: int | None = None     # the episode length assumed (None: the cap, costmodel.episode_steps)

    @classmethod
    def of(cls, cfg: Config, n_policies: int, cpus: float, learner_updates_per_s: float,
           episode_steps: int | None = None) -> "Layout":
        """The layout of `cfg`'s own placement plan (runtime/placement.py): its evaluators and collectors."""
        from emcluster_dist.runtime.placement import layout

        plan = layout(cfg, n_policies, 0.0, 0.0, 0.0)
        return cls(cpus, plan.evaluators, plan.collectors_per_policy, learner_updates_per_s, episode_steps)


@dataclass
class Prediction:
    e_step_s: float
    m_step_s: list[float]            # per iteration
    eval_steps: int                  # per E-step
    played: int                      # env steps per policy per M-step
    updates: list[int]               # per iteration, all policies
    e_bound: str                     # what limits the E-step
    m_bound: list[str]
    e_cpu_s: float = 0.0             # CPU seconds of one E-step (all evaluators)
    m_cpu_s: list[float] | None = None     # CPU seconds of each M-step (all plays, updates and batches)
    cpus: float = 0.0

    def iteration_s(self, iteration: int, schedule: str = "sync") -> float:
        """E-step and M-step of `iteration`: one after the other (sync); under overlap, from iteration 1 on,
        side by side: the longer of the two, and no less than both halves' CPU time over the CPUs."""
        e, m = self.e_step_s, self.m_step_s[iteration]
        if schedule == "sync" or iteration == 0:
            return e + m
        shared = (self.e_cpu_s + self.m_cpu_s[iteration]) / self.cpus if self.m_cpu_s and self.cpus else 0.0
        return max(e, m, shared)

    def loop_s(self, schedule: str = "sync") -> float:
        """Every iteration (em.schedule `schedule`), then the final E-step."""
        return sum(self.iteration_s(i, schedule) for i in range(len(self.m_step_s))) + self.e_step_s


def whole_episodes(budget: int, episode: int | None, writers: int = 1) -> int:
    """Steps `writers` environments play between them to cover `budget` in whole episodes of `episode`
    steps each (None: exactly the budget): each plays whole episodes until the budget is covered."""
    if not episode:
        return budget
    return writers * math.ceil(budget / (writers * episode)) * episode


def episode_steps(cfg: Config, episode: int | None = None) -> int | None:
    """The episode length the model assumes: `episode`, else the task set's cap (untrained Atari agents
    often reach it; trained ones end sooner, so this is the costly case)."""
    return episode or getattr(cfg.tasks, "max_episode_steps", None)


def pair_steps(cfg: Config, episode: int | None = None) -> int:
    """Greedy steps one (policy, task) pair plays: whole episodes until `eval_steps`."""
    if cfg.em.eval_steps is None:
        raise ValueError("the cost model covers step-budget E-steps (em.eval_steps)")
    return whole_episodes(cfg.em.eval_steps, episode_steps(cfg, episode))


def updates_in(cfg: Config, iteration: int, played: int | None = None) -> int:
    """Updates one policy makes in the M-step of `iteration` when it plays `played` steps in each
    (default T_M): IQN.on_env_step makes one every update_period steps once the policy has played
    more than min_replay."""
    a, t_m = cfg.algorithm, played or cfg.em.steps_per_m_step
    first, last = iteration * t_m + 1, (iteration + 1) * t_m     # the policy's cumulative env steps
    start = max(first, a.min_replay + 1)
    if start > last:
        return 0
    return last // a.update_period - (start - 1) // a.update_period


def _makespan(jobs: list[float], workers: int) -> float:
    """Longest first onto the least loaded of `workers` (what a pool with work left over does)."""
    loads = [0.0] * max(1, workers)
    for job in sorted(jobs, reverse=True):
        loads[loads.index(min(loads))] += job
    return max(loads)


def predict(cfg: Config, rates: Rates, layout: Layout) -> Prediction:
    from emcluster_dist.evaluator import eval_batch_size, eval_envs, work_items
    from emcluster_dist.tasks import make_task_set

    tasks = len(make_task_set(cfg.tasks).names)
    n = policies_of(cfg.em, tasks)
    steps = pair_steps(cfg, layout.episode_steps)
    items = work_items([(p, t) for p in range(n) for t in range(tasks)], eval_batch_size(cfg, n_tasks=tasks),
                       layout.evaluators)
    # an item plays its tasks in batches of eval_batch_size(cfg) tasks (the last may be smaller), each
    # on at most the evaluator's slots (eval_batch queue: a batch of more tasks than slots queues them)
    per_batch, slots = eval_batch_size(cfg, n_tasks=tasks), eval_envs(cfg, tasks)

    def item_s(n_tasks: int) -> float:
        full, rest = divmod(n_tasks, per_batch)
        return sum(k * steps / rates.eval_rate(min(k, slots)) for k in [per_batch] * full + ([rest] if rest else []))

    jobs = [item_s(len(item_tasks)) for _, item_tasks in items]
    by_evaluator = _makespan(jobs, layout.evaluators)
    by_cpus = sum(jobs) / layout.cpus
    e_step = max(by_evaluator, by_cpus)
    e_bound = "the busiest evaluator" if by_evaluator >= by_cpus else "CPUs"

    k = layout.collectors_per_policy
    # each collector (or the learner) and each of its environments finishes the episode it is in
    writers = max(k, 1) * cfg.runtime.train_envs_per_actor
    t_m = whole_episodes(cfg.em.steps_per_m_step, episode_steps(cfg, layout.episode_steps), writers)
    m_steps, updates, bounds, m_cpu = [], [], [], []
    for iteration in range(cfg.em.iterations):
        u = updates_in(cfg, iteration, t_m)
        learn_s = u / layout.learner_updates_per_s
        sample_s = u * rates.sample_s
        if k:
            play_s = t_m / (k * rates.collect_steps_per_s)
            policy_s = max(play_s, learn_s)
        else:                                          # the learner plays between its updates
            play_s = t_m / rates.collect_steps_per_s
            policy_s = play_s + learn_s
        cpu_s = n * (t_m / rates.collect_steps_per_s + learn_s + sample_s)
        by_cpus = cpu_s / layout.cpus
        m_steps.append(max(policy_s, by_cpus))
        m_cpu.append(cpu_s)
        updates.append(n * u)
        bounds.append("CPUs" if by_cpus > policy_s else ("updates" if learn_s >= play_s else "play"))
    return Prediction(e_step, m_steps, n * tasks * steps, t_m, updates, e_bound, bounds, sum(jobs), m_cpu,
                      layout.cpus)


@dataclass
class Footprint:
    """One policy group's memory and its update batches' traffic over `nodes` nodes."""

    nodes: int
    replay_bytes: int              # what one replay actor asks Ray for
    groups_per_node: int           # policy groups (learner and replay) on the fullest node
    batch_bytes: int               # one update batch as shipped from the replay actor
    batches: int                   # update batches per iteration, all policies (the last iteration's)

    @property
    def memory_per_node(self) -> int:
        """Replay memory the fullest node holds (what Ray is asked to reserve there)."""
        return self.groups_per_node * self.replay_bytes

    @property
    def batch_bytes_apart(self) -> int:
        """Bytes of update batches that would cross nodes per iteration with every replay on another
        node than its learner (co-located: none)."""
        return self.batches * self.batch_bytes if self.nodes > 1 else 0


def footprint(cfg: Config, nodes: int, prediction: Prediction) -> Footprint:
    """The memory and batch traffic of `cfg`'s layout over `nodes` nodes: the policy groups spread as
    evenly as they fit (Ray places each where its memory fits), the batches of `prediction`'s last
    M-step."""
    from emcluster_dist.frame_replay import batch_bytes
    from emcluster_dist.runtime.placement import replay_bytes
    from emcluster_dist.tasks import make_task_set

    task_set = make_task_set(cfg.tasks)
    n = policies_of(cfg.em, len(task_set.names))
    per_policy = prediction.updates[-1] // n if prediction.updates else 0
    return Footprint(nodes, replay_bytes(cfg, task_set), math.ceil(n / max(1, nodes)),
                     batch_bytes(cfg.algorithm.batch_size, task_set.observation_space), per_policy * n)
