"""The sections every run has, each with the checks that need only itself: em (the E/M loop), replay,
runtime, faults, observe. The kinded sections (tasks, algorithm) live with their task set and
algorithm (tasks/*.py, algorithms/*.py); rules across sections are in config/rules.py."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from emcluster_dist.config.fields import ConfigError, bounded


Strategy = Literal["em", "single", "per_task", "random_fixed"]


@dataclass
class EMConfig:
    """The E/M loop."""

    strategy: Strategy = "em"
    """em: reassign every E-step; single (SP): one policy, all tasks; per_task (PPT): one policy per task; random_fixed: one random partition drawn at start."""
    n_policies: int | Literal["auto", "grow"] = bounded(4, ge=1, le=1024)
    """Number of policies for em and random_fixed (single uses 1, per_task one per task); auto (em only, beyond the paper): start with max_policies and let the loop retire the ones it does not need (em/auto_n.py); grow (em only, beyond the paper): start with one policy and split a cluster in two when its tasks' returns spread apart, up to max_policies (em/grow.py)."""
    max_policies: int = bounded(8, ge=1, le=1024)
    """With n_policies auto: the policies the run starts with; with grow: the most it may grow to (it holds one learner more, for the parent of a split on trial beside its two children)."""
    auto_tolerance: float = bounded(0.05, ge=0.0)
    """With n_policies auto or grow: a task's candidates are the live policies within this fraction of |best return| of its best; it goes to the candidate the plain argmax gives the most tasks."""
    retire_after: int | None = bounded(None, ge=1)
    """With n_policies auto: a live policy that holds no task at this many consecutive E-steps retires (no more M-steps or evaluation); unset: min(5, max(1, iterations // 20))."""
    retire_warmup: int | None = bounded(None, ge=0)
    """With n_policies auto: no policy retires and no merge trial starts during the first this many E-steps (untrained policies' scores are noise); unset: min(10, iterations // 10)."""
    merge_trial: int | None = bounded(None, ge=0)
    """With n_policies auto: E-steps a merge trial suspends the smallest cluster's policy for, to see whether the other policies can hold its tasks (em/auto_n.py); 0: no trials; unset: min(10, max(1, iterations // 20))."""
    split_gain: float = bounded(0.25, gt=0.0)
    """With n_policies grow: a split starts on a policy whose returns over its tasks spread by more than this fraction of the largest |return|, and is kept when its two children, trained apart beside it, beat it on its tasks by more than this fraction of its summed |returns| (the mean over the trial's E-steps): the price of one more policy (em/grow.py)."""
    split_trial: int | None = bounded(None, ge=1)
    """With n_policies grow: E-steps after a split starts at which it is judged (kept or undone); unset: min(5, max(1, iterations // 20))."""
    grow_warmup: int | None = bounded(None, ge=0)
    """With n_policies grow: E-steps at the start in which no split starts; unset: min(10, iterations // 10)."""
    steps_per_m_step: int = bounded(500, ge=1, le=10**9)
    """T_M: environment steps each policy trains per M-step (whole episodes; the last one is finished)."""
    eval_episodes: int = bounded(3, ge=1, le=100_000)
    """Greedy episodes per (policy, task) pair in the E-step."""
    eval_steps: int | None = bounded(None, ge=1, le=10**9)
    """If set, each pair runs whole episodes until this many steps instead (Atari: 27,000), and scores their mean return."""
    held_out_episodes: int | None = bounded(None, ge=1, le=100_000)
    """The held-out score after the last E-step: with eval_episodes, this many episodes per task; with eval_steps, at least this many whole episodes as well as the step budget (a long episode would otherwise be the whole score); unset: the E-step's budget."""
    iterations: int = bounded(200, ge=1, le=10**6)
    """Number of E/M iterations; a final E-step follows the last M-step."""
    task_sampling: Literal["uniform", "least_transitions"] = "uniform"
    """M-step task choice per episode: uniform over the assigned tasks, or the assigned task with the fewest steps so far in this M-step."""
    assignment: Literal["hard", "soft"] = "hard"
    """hard: each policy trains on the tasks it wins (the paper); soft: each policy samples every task in proportion to the task's weight on it, a softmax over policies of the task's normalised E-step returns (em/soft.py); the argmax stays the reported assignment. em only, with task_sampling uniform."""
    soft_temperature: float = bounded(0.1, gt=0.0)
    """The soft weights' temperature on returns normalised to [0, 1] per task: small approaches the hard argmax, large an even spread."""
    e_step: Literal["full", "racing"] = "full"
    """full: every pair plays the whole budget (the paper); racing: per task the candidates play rounds and a policy confidently below the task's leader leaves its race (em/racing.py); em only."""
    racing_confidence: float = bounded(0.95, gt=0.5, lt=1.0)
    """With e_step racing: the one-sided confidence of the paired t-test and the sign test that both must pass to drop a policy from a task's race, over all its rounds (each round tests at 1 - (1 - racing_confidence) / (rounds - 1))."""
    racing_margin: float = bounded(0.01, ge=0.0, lt=1.0)
    """With e_step racing: a policy leaves a task's race only when confidently below the leader by more than this share of the leader's |mean return| (near-ties play the whole budget)."""
    racing_round: int = bounded(2, ge=1)
    """With e_step racing and eval_episodes: episodes per pair per round; the elimination tests run after each (em/racing.py)."""
    racing_share: float = bounded(0.125, gt=0.0, le=1.0)
    """With e_step racing and eval_steps: the share of the step budget each round adds per pair."""
    schedule: Literal["sync", "overlap"] = "sync"
    """sync: each E-step, then the M-step on its assignment (the paper); overlap (beyond the paper): from the second iteration on, the E-step scoring the policies as the last M-step left them runs while the next M-step trains them on the assignment of the E-step before (one iteration stale), so evaluators and learners work at once (driver.py; docs/configs.md says how it combines with the other em options)."""

    def check(self) -> None:
        # the options beyond the paper act on assignments, which only strategy em makes
        if self.n_policies in ("auto", "grow") and self.strategy != "em":
            raise ConfigError(f"em.n_policies: {self.n_policies} is for strategy em, not {self.strategy}")
        if self.n_policies == "grow":
            # a growing run decides splits from full E-steps' hard argmax, each M-step after its E-step
            for key, value, want in (("e_step", self.e_step, "full"), ("assignment", self.assignment, "hard"),
                                     ("schedule", self.schedule, "sync")):
                if value != want:
                    raise ConfigError(f"em.{key}: {value} does not compose with em.n_policies grow (its splits are "
                                      f"judged on {want} E-steps); use em.{key}: {want} or another em.n_policies")
            if self.max_policies < 2:
                raise ConfigError("em.max_policies: a growing run needs room for 2 policies at least")
        if self.assignment == "soft" and self.strategy != "em":
            raise ConfigError(f"em.assignment: soft assignments are for strategy em, not {self.strategy}")
        if self.e_step == "racing" and self.strategy != "em":
            raise ConfigError(f"em.e_step: racing decides assignments, and strategy {self.strategy} does not use them; "
                              "use it with strategy em")
        if self.assignment == "soft" and self.task_sampling != "uniform":
            raise ConfigError("em.assignment: soft samples each episode's task by its weights; set em.task_sampling: uniform")


@dataclass
class ReplayConfig:
    """Where a replay-based algorithm's buffers live (ignored by online algorithms such as tabular_q)."""

    actor: bool = True
    """One replay-buffer actor per policy; false keeps each buffer inside its learner's process."""
    chunk: int = bounded(128, ge=1)
    """Transitions the learner sends to its replay actor per call."""
    prefetch: int = bounded(32, ge=1)
    """Batches fetched per sample call; the next call is in flight while these train."""
    persist: bool | None = None
    """Write every transition to the run directory (replay/policy_NNN/, Arrow IPC segments, in the background, each M-step's new rows only) so that a resume or a restarted replay actor gets the buffer back exactly; needs replay.actor. null, the default: on wherever the algorithm has a replay and replay.actor is on (the saved config.yaml says which). false: a resume, or a replay actor replaced, starts from an empty replay and warms up again (said at start and when it happens, and recorded in summary.json): the run is not exact."""
    segment_rows: int = bounded(50_000, ge=1)
    """Transitions per segment file when persisting."""

    def check(self) -> None:
        if self.persist and not self.actor:
            raise ConfigError("replay.persist: needs replay.actor (the replay actor writes the segments)")


# The smallest CPU share an actor may get, given or from an even split (runtime/placement.plan_cpus):
# below it a run makes more processes (each about 140 MB, with its own environments) than the CPUs can
# serve, and at a share that rounds to 0 Ray would not limit them at all.
MIN_CPU_SHARE = 0.02


@dataclass
class RuntimeConfig:
    """Where and how the workers run."""

    address: str | None = None
    """Ray cluster to join ("auto", "host:6379", "ray://..."); null starts a local instance."""
    num_cpus: int | None = bounded(None, ge=1, le=100_000)
    """CPUs of the local instance; null means all of this machine's. Not allowed with address."""
    memory_gib: float | None = bounded(None, gt=0.0)
    """Memory (GiB) the local instance lets its actors ask for: Ray's `memory` resource, which each replay actor asks for its capacity (docs/deploying.md); null: Ray's default (most of the memory free at start, less the object store). Not allowed with address."""
    evaluators: int = bounded(2, ge=1, le=10_000)
    """Number of evaluator actors."""
    learner_cpus: float | None = bounded(None, ge=MIN_CPU_SHARE)
    """Logical CPUs per learner actor; null shares the cluster's CPUs among all actors."""
    evaluator_cpus: float | None = bounded(None, ge=MIN_CPU_SHARE)
    """Logical CPUs per evaluator actor; null shares the cluster's CPUs among all actors."""
    learner_gpus: float = bounded(0.0, ge=0.0)
    """GPUs per learner actor (fractions share a GPU); > 0 runs the learner's torch on CUDA."""
    evaluator_gpus: float = bounded(0.0, ge=0.0)
    """GPUs per evaluator actor (fractions share a GPU); > 0 runs its acting forward passes on CUDA."""
    envs_per_actor: int | None = bounded(None, ge=1, le=10_000)
    """Environments an evaluator steps at once, with one forward pass per step for all of them; null: the task set's default (chain and corner grid 16, pendulum 140, Atari and the walkers 8). 1 plays one environment at a time."""
    eval_batch: Literal["fixed", "pool", "queue"] = "fixed"
    """How many tasks a step-budget E-step's batch (and so the smallest work item) plays together: fixed, envs_per_actor; pool, sized to the evaluators: at most envs_per_actor and at most the full E-step's pairs over runtime.evaluators (at least 1), so that no item is longer than an evaluator's mean load where the pairs allow it; queue, all of a policy's tasks on envs_per_actor slots, a slot whose task is done taking the next (one work item per policy; slots idle only at the end of a policy's E-step, where fixed idles them at each batch's end). A batch's size changes its scores, so under pool they depend on runtime.evaluators (a resume that changes it is refused), and a resume that changes eval_batch is refused. Needs em.eval_steps."""
    train_envs_per_actor: int = bounded(1, ge=1, le=10_000)
    """Environments a learner that plays its own episodes, or a collector, steps at once (one forward pass per step for all); the updates per env step stay the algorithm's. 1, the default, plays the paper's one environment at a time. With several, a frame replay (iqn) holds each environment's episode back until it ends, then stores it whole."""
    inference_dtype: Literal["auto", "float32", "bfloat16", "float16"] = "auto"
    """Precision of acting forward passes (evaluators, collectors, learners playing), never of learning: auto picks bfloat16 on CUDA or on a CPU with native bfloat16 units (amx_bf16 or avx512_bf16 in its flags) and float32 elsewhere, per actor (emcluster_dist/precision.py); bfloat16 on a CPU (fast with AMX or AVX-512 BF16; slower without; iqn acts with a copy of its network cast once per weight change, td3 autocasts), float16 needs the acting actors on CUDA. torch algorithms only (tabular_q takes auto or float32)."""
    collectors: int = bounded(0, ge=0, le=10_000)
    """Collector actors per policy (replay-based algorithms with replay.actor): they play the M-step's episodes with the latest weights and feed the policy's replay actor while its learner only trains; 0 has the learner play them itself."""
    collector_cpus: float | None = bounded(None, ge=MIN_CPU_SHARE)
    """Logical CPUs per collector actor; null shares the cluster's CPUs among all actors."""
    collector_gpus: float = bounded(0.0, ge=0.0)
    """GPUs per collector actor (fractions share a GPU); > 0 runs its acting forward passes on CUDA."""
    collector_sync_steps: int = bounded(1000, ge=1)
    """Env steps a collector plays per round; each round starts with the learner's newest weights."""
    collector_order: Literal["arrival", "fixed"] = "fixed"
    """How a learner takes its collectors' rounds: fixed, the default, in the order handed out, each taken only when the updates owed for the earlier ones are done, the learner adding the round's steps to the replay itself: a run is bit-reproducible and a redone or resumed M-step identical (docs/fault-tolerance.md), at the cost of the data's extra hop through the learner and of waiting on each round in turn (docs/scaling.md measures it); arrival, each as it comes back, the collectors writing straight into the replay actor (the interleaving of data and updates depends on timing, so a run is not bit-reproducible and a resume is not exact). Without collectors it has no effect (runs saved before fixed became the default say arrival)."""
    include_dashboard: bool = False
    """Start the Ray dashboard with a local instance (bound to 127.0.0.1)."""
    start_timeout_s: float | None = bounded(None, gt=0.0)
    """Seconds the run's actors (and any replacement) may take to be placed and started; past it the run stops naming the actors and resources that could not be placed. null: 300 on a local instance, 1800 when joining a cluster (an autoscaler may be adding nodes)."""

    def check(self) -> None:
        if self.collector_gpus > 0 and not self.collectors:
            raise ConfigError("runtime.collector_gpus: set runtime.collectors too")
        for key in ("learner_gpus", "evaluator_gpus", "collector_gpus"):
            gpus = getattr(self, key)
            if gpus > 1 and gpus != int(gpus):
                raise ConfigError(f"runtime.{key}: above 1 it must be a whole number (Ray's rule), got {gpus}")
        if self.address is not None and self.num_cpus is not None:
            raise ConfigError("runtime.num_cpus: sets the CPUs of a local instance; a cluster given by runtime.address "
                              "has its own")
        if self.address is not None and self.memory_gib is not None:
            raise ConfigError("runtime.memory_gib: sets the memory of a local instance; a cluster given by "
                              "runtime.address has its own")


@dataclass
class FaultsConfig:
    """What the run survives and what stops it (docs/fault-tolerance.md)."""

    max_failures: int = bounded(3, ge=0)
    """Actor failures survived per run (a dead or hung evaluator, a dead or hung learner, a dead replay actor); one more stops the run, last checkpoint intact."""
    eval_timeout_s: float | None = bounded(1800.0, gt=0.0)
    """Seconds an evaluator may spend on one work item (a policy on a few tasks), counted from when it starts running, before it counts as hung, is replaced and its work rescheduled; null waits forever."""
    m_step_stall_s: float | None = bounded(600.0, gt=0.0)
    """Seconds a learner's M-step may go without progress (an environment step played, a collector's round received or an update made) before the learner counts as hung: it is killed and replaced with its replay actor and collectors where they do not answer, as a dead one is, and its M-step redone; the same deadline bounds each replay actor's write to disk (replay.persist). null waits forever."""
    on_nonfinite: Literal["stop", "skip"] = "stop"
    """A NaN or inf reward, observation or loss: stop the run naming policy, task and step, or skip it (the episode ends there, the update is dropped) and count it."""


@dataclass
class WandbConfig:
    """Weights & Biases (the `wandb` extra): the driver alone logs one W&B run per training run (observe/wandb.py)."""

    mode: Literal["off", "offline", "online"] = "off"
    """off: no W&B; offline: write the W&B run under the run directory's wandb/ (no network; `wandb sync` uploads it later); online: log to the W&B server as the run goes (needs WANDB_API_KEY or `wandb login`)."""
    project: str = "emcluster_dist"
    """The W&B project the run goes to."""
    entity: str | None = None
    """The W&B team or user; null: the account's default entity."""

    def check(self) -> None:
        if self.mode != "off" and not self.project.strip():
            raise ConfigError("observe.wandb.project: must name a project (W&B logs every run into one)")


@dataclass
class ObserveConfig:
    """What the run writes to its directory."""

    tensorboard: bool = True
    """Write TensorBoard events under tb/."""
    checkpoint_every: int = bounded(1, ge=1)
    """Save a checkpoint every this many iterations (and always after the last)."""
    keep_checkpoints: int = bounded(0, ge=0)
    """Keep the newest this many checkpoints; 0 keeps all."""
    progress_interval_s: float = bounded(5.0, ge=0.0)
    """Seconds between progress lines when the console is not a terminal."""
    plot_every: int = bounded(100, ge=0)
    """Draw the learning curve and the assignment picture (as `emcluster plot`) into TensorBoard every this many E-steps, and at the last; 0 never."""
    wandb: WandbConfig = field(default_factory=WandbConfig)
    """Weights & Biases, off by default: observe.wandb.mode, .project, .entity."""
    callbacks: list[str] = field(default_factory=list)
    """Users' own code at each E-step's, M-step's and the run's end: import paths package.module:Name of classes (or factories) with on_e_step, on_m_step, on_run_end (emcluster_dist/callbacks.py); they run in the driver, in this order."""

    def check(self) -> None:
        self.wandb.check()
