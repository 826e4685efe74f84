"""Typed configuration: one dataclass per component, loaded from YAML.

A config file has the top-level keys `name` and `seed` and one section per
component: `tasks`, `algorithm`, `em`, `runtime`, `observe`. The `tasks` and
`algorithm` sections pick their dataclass by their `kind` key. Every field has
a default; a file names only what it changes.

Loading is strict: an unknown key, a value of the wrong type, a value out of
range or an impossible combination raises `ConfigError` with one line naming
the field. `--set section.key=value` overrides are applied to the raw mapping
before validation, so they are checked exactly like the file.
"""
from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Union

import yaml


class ConfigError(ValueError):
    """A config that cannot be run; the message names the field."""


def _bounded(default: Any, *, ge: float | None = None, gt: float | None = None,
             le: float | None = None, lt: float | None = None) -> Any:
    """A dataclass field with range constraints checked at load time."""
    bounds = {k: v for k, v in dict(ge=ge, gt=gt, le=le, lt=lt).items() if v is not None}
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata=bounds)
    return field(default=default, metadata=bounds)


def _list(default: list) -> Any:
    return field(default_factory=lambda: [list(x) if isinstance(x, list) else x for x in default])


# ---------------------------------------------------------------- task sets

# The paper's corner grid: three goals per corner, in the reference code's task order.
CORNER_GOALS_7 = [[0, 0], [1, 0], [0, 1], [0, 6], [1, 6], [0, 5],
                  [6, 6], [5, 6], [6, 5], [6, 0], [5, 0], [6, 1]]


@dataclass
class ChainTasks:
    """The 1-D chain: start in the middle, the goal at one end (paper A.1; reference 1.1)."""

    kind: Literal["chain"] = "chain"
    length: int = _bounded(51, ge=3)
    """Number of states; the two ends are the goals."""
    start: int | None = None
    """Start state; null means the middle, length // 2."""
    reward_periods: list[int] = _bounded([16, 0, 2, 4, 8], ge=0)
    """One reward schedule per entry: k > 0 pays +-1/|goal - pos| at positions that are multiples of k; 0 pays only at the goal. Each schedule gives a right-goal and a left-goal task."""
    step_cost: float = _bounded(0.1, ge=0.0)
    """Paid on every step (reference code; the paper's text omits it)."""
    goal_reward: float = 20.0
    """Added on reaching the goal."""
    train_max_steps: int = _bounded(50, ge=1)
    """Time limit (truncation) of training episodes."""
    eval_max_steps: int = _bounded(50, ge=1)
    """Time limit (truncation) of E-step evaluation episodes."""


@dataclass
class CornerGridTasks:
    """The corner grid world: start at the centre, one goal cell per task (paper A.1; reference 1.2)."""

    kind: Literal["corner_grid"] = "corner_grid"
    size: int = _bounded(7, ge=2)
    """Edge length of the square grid."""
    start: list[int] | None = None
    """Start cell [x, y]; null means the centre."""
    goals: list[list[int]] = _list(CORNER_GOALS_7)
    """Goal cells [x, y], one task each, in task order."""
    goal_reward: float = 10.0
    """Reward on reaching the goal (which terminates the episode); other steps pay 1/euclidean distance."""
    train_max_steps: int = _bounded(50, ge=1)
    """Time limit (truncation) of training episodes."""
    eval_max_steps: int = _bounded(7, ge=1)
    """Time limit (truncation) of E-step evaluation episodes (reference code: 7)."""


@dataclass
class PendulumTasks:
    """The gymnasium pendulum with one pole length per task (paper A.2; reference 1.3)."""

    kind: Literal["pendulum"] = "pendulum"
    lengths: list[float] = _bounded([0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3], gt=0.0)
    """Pole length of each task, in task order; the length enters only the dynamics."""
    gravity: float = _bounded(10.0, gt=0.0)
    """Gravitational acceleration g."""
    train_max_steps: int = _bounded(500, ge=1)
    """Time limit (truncation) of training episodes (reference code: 500)."""
    eval_max_steps: int = _bounded(200, ge=1)
    """Time limit (truncation) of E-step evaluation episodes (reference code: 200)."""


ATARI_12 = ["Alien", "Assault", "BankHeist", "ChopperCommand", "DemonAttack", "Jamesbond", "MsPacman", "Phoenix",
            "Riverraid", "SpaceInvaders", "WizardOfWor", "Zaxxon"]


@dataclass
class AtariTasks:
    """Atari games through ale-py with the Machado et al. / Dopamine protocol (paper A.4)."""

    kind: Literal["atari"] = "atari"
    games: list[str] = _list(ATARI_12)
    """ALE game ids (ALE/<id>-v5), one task each, in task order; default the paper's 12."""
    sticky_actions: float = _bounded(0.25, ge=0.0, le=1.0)
    """Probability that a frame repeats the previous action (Machado et al. 2018)."""
    frame_skip: int = _bounded(4, ge=1)
    """Frames per agent step; the last two are max-pooled."""
    screen_size: int = _bounded(84, ge=8)
    """Observations are grayscale frames area-resized to this size squared."""
    frame_stack: int = _bounded(4, ge=1)
    """Frames per observation, newest last, zeros before the episode's first."""
    max_episode_steps: int = _bounded(27_000, ge=1)
    """Agent steps per episode before it is cut (27,000 = 108,000 frames)."""


# BipedalWalker geometry in meters: gymnasium's terrain step is 14/30 m, the walker starts at 4.67 m,
# gymnasium's course ends at 88.67 m (190 steps).
_STEP_M = 14 / 30
_COURSE_M = 190 * _STEP_M


@dataclass
class BipedalTrackTasks:
    """BipedalWalker track and field (paper A.3; reference 1.4): different rewards, one body, flat ground."""

    kind: Literal["bipedal_track"] = "bipedal_track"
    tasks: list[str] = _list(["high_jump", "long_jump", "sprint", "medium_run", "marathon", "hurdles"])
    """Which events, in task order (each at most once): high_jump, long_jump, sprint, medium_run, marathon, hurdles."""
    leg_length: float = _bounded(45.0, gt=0.0)
    """Length of each leg segment in gymnasium's 1/30 m units (its own walker: 34; the paper: 45)."""
    long_jump_finish: float = _bounded(0.3 * _COURSE_M, gt=0.0)
    """x (m) that ends a long-jump episode (reference code: 0.3 of the course, 26.6 m)."""
    sprint_finish: float = _bounded(0.3 * _COURSE_M, gt=0.0)
    """x (m) of the sprint's finish line (0.3 of the course, 26.6 m)."""
    medium_run_finish: float = _bounded(0.5 * _COURSE_M, gt=0.0)
    """x (m) of the medium run's finish line (44.3 m)."""
    marathon_finish: float = _bounded(_COURSE_M, gt=0.0)
    """x (m) of the marathon's and the hurdles' finish line (the whole course, 88.67 m)."""
    hurdle_height: float = _bounded(1.0, gt=0.0)
    """Height of a hurdle (m)."""
    hurdle_width: float = _bounded(_STEP_M, gt=0.0)
    """Width of a hurdle (m; one terrain step)."""
    hurdle_spacing: float = _bounded(4.0, gt=0.0)
    """Ground between two hurdles (m)."""
    first_hurdle: float = _bounded(20 * _STEP_M, gt=0.0)
    """x (m) of the first hurdle's left edge (the end of the start pad, 9.33 m)."""
    energy_cost: float = _bounded(3.5e-4, ge=0.0)
    """Energy cost c: each step pays c * 80 * sum |a_i| (paper: 3.5e-4)."""
    marathon_energy_cost: float = _bounded(3.5e-4, ge=0.0)
    """The marathon's energy cost (the reference code used 6.5e-4; the paper names 3.5e-4)."""
    fall_penalty: float = _bounded(100.0, ge=0.0)
    """A fall (hull on the ground, or leaving the course to the left) ends the episode with -this."""
    train_max_steps: int = _bounded(2000, ge=1)
    """Time limit (truncation) of training episodes."""
    eval_max_steps: int = _bounded(2000, ge=1)
    """Time limit (truncation) of E-step evaluation episodes."""


@dataclass
class BipedalLegsTasks:
    """BipedalWalker leg length x obstacles (paper A.3; reference 1.5): gymnasium's reward, different bodies and stumps."""

    kind: Literal["bipedal_legs"] = "bipedal_legs"
    leg_lengths: list[float] = _bounded([25.0, 35.0, 45.0], gt=0.0)
    """Leg segment lengths (1/30 m units); each is tried with every obstacle spacing."""
    obstacle_spacings: list[float] = _bounded([0.0, 2.0, 4.0], ge=0.0)
    """Ground between two stumps (m), one task each per leg length; 0 is flat ground with no stump."""
    obstacle_height: float = _bounded(0.25, gt=0.0)
    """Height of a stump (m)."""
    obstacle_width: float = _bounded(_STEP_M, gt=0.0)
    """Width of a stump (m; one terrain step)."""
    first_obstacle: float = _bounded(20 * _STEP_M, gt=0.0)
    """x (m) of the first stump's left edge (the end of the start pad)."""
    finish_x: float = _bounded(_COURSE_M, gt=0.0)
    """x (m) that ends an episode (gymnasium's finish line, 88.67 m)."""
    energy_cost: float = _bounded(3.5e-4, ge=0.0)
    """Energy cost c: each step pays c * 80 * sum |a_i| (gymnasium's own 3.5e-4)."""
    fall_penalty: float = _bounded(100.0, ge=0.0)
    """A fall ends the episode with -this (gymnasium: 100)."""
    train_max_steps: int = _bounded(2000, ge=1)
    """Time limit (truncation) of training episodes."""
    eval_max_steps: int = _bounded(2000, ge=1)
    """Time limit (truncation) of E-step evaluation episodes."""


_TRACK_EVENTS = ("high_jump", "long_jump", "sprint", "medium_run", "marathon", "hurdles")
TASK_CONFIGS: dict[str, type] = {"chain": ChainTasks, "corner_grid": CornerGridTasks, "pendulum": PendulumTasks,
                                 "atari": AtariTasks, "bipedal_track": BipedalTrackTasks,
                                 "bipedal_legs": BipedalLegsTasks}
TaskConfig = Union[ChainTasks, CornerGridTasks, PendulumTasks, AtariTasks, BipedalTrackTasks, BipedalLegsTasks]

# --------------------------------------------------------------- algorithms


@dataclass
class TabularQConfig:
    """Tabular Q-learning with epsilon-greedy exploration (paper A.1; reference section 4)."""

    kind: Literal["tabular_q"] = "tabular_q"
    alpha: float = _bounded(0.2, gt=0.0, le=1.0)
    """Learning rate."""
    gamma: float = _bounded(0.9, ge=0.0, le=1.0)
    """Discount factor."""
    epsilon0: float = _bounded(0.2, ge=0.0, le=1.0)
    """Initial exploration rate."""
    epsilon_decay: float = _bounded(1e-6, ge=0.0, lt=1.0)
    """epsilon_t = epsilon0 * (1 - epsilon_decay) ** t, t = the policy's cumulative training steps."""
    bootstrap_truncated: bool = True
    """Bootstrap from the next state when an episode is cut by its time limit (the correct target). false treats the time limit as terminal, as the reference code did."""


@dataclass
class TD3Config:
    """TD3 (Fujimoto et al. 2018); defaults are the pendulum settings of paper Table 1."""

    kind: Literal["td3"] = "td3"
    hidden: list[int] = _bounded([64, 64], ge=1)
    """Hidden layer widths of the actor and of each critic (ReLU)."""
    lr: float = _bounded(3e-3, gt=0.0)
    """Adam learning rate of actor and critics."""
    batch_size: int = _bounded(128, ge=1)
    """Transitions per gradient update."""
    update_rate: float = _bounded(1.0, gt=0.0)
    """Gradient updates per environment step (paper Table 1: 1; the reference code used 1/5)."""
    policy_delay: int = _bounded(3, ge=1)
    """Critic updates per actor and target update."""
    exploration_noise: float = _bounded(0.05, ge=0.0)
    """Std of the Gaussian noise added to the actor's action while training, in units of half the action range."""
    target_noise: float = _bounded(0.1, ge=0.0)
    """Std of the target policy smoothing noise, in the same units."""
    noise_clip: float = _bounded(0.5, ge=0.0)
    """Both noises are clipped to +-noise_clip."""
    gamma: float = _bounded(0.99, ge=0.0, le=1.0)
    """Discount factor."""
    tau: float = _bounded(0.005, gt=0.0, le=1.0)
    """Polyak rate of the target networks."""
    warmup_steps: int = _bounded(10_000, ge=0)
    """Environment steps (per policy) before the first update."""
    random_warmup: bool = True
    """Act uniformly at random during the warm-up (the reference code used the untrained actor)."""
    buffer_capacity: int = _bounded(2_000_000, ge=1)
    """Replay capacity in transitions, per policy."""
    torch_threads: int = _bounded(1, ge=1)
    """torch threads per learner or evaluator process (small nets are fastest on one)."""


@dataclass
class MultiTaskTD3Config(TD3Config):
    """The multi-task TD3 baselines' extra settings: how the one network is sized against EM's n policies."""

    match_policies: int = _bounded(4, ge=0)
    """Widen the first hidden layer until the network has at least as many parameters as this many single-task TD3 agents of match_hidden (paper A.2); 0 keeps hidden as given."""
    match_hidden: list[int] = _bounded([64, 64], ge=1)
    """Hidden widths of the single-task TD3 agents to match."""


@dataclass
class MultiHeadTD3Config(MultiTaskTD3Config):
    """Multi-head TD3 (paper A.2): per-task input and output layers around shared hidden layers, a replay ring of buffer_capacity per task."""

    kind: Literal["multihead_td3"] = "multihead_td3"
    hidden: list[int] = _bounded([96, 64], ge=1)
    """Hidden widths; the first layer is per task, the rest shared (at least two layers)."""


@dataclass
class PCGradTD3Config(MultiTaskTD3Config):
    """PCGrad TD3 (Yu et al. 2020): shared hidden layers, per-task output layers, conflicting task gradients projected."""

    kind: Literal["pcgrad_td3"] = "pcgrad_td3"
    hidden: list[int] = _bounded([128, 128], ge=1)
    """Hidden widths, all shared (paper A.2: 128, 128 for pendulum)."""


@dataclass
class IQNConfig:
    """IQN (Dabney et al. 2018) with a Nature-DQN torso and one output head per game (paper A.4); Dopamine's defaults."""

    kind: Literal["iqn"] = "iqn"
    num_tau_samples: int = _bounded(64, ge=1)
    """N: quantile samples of the online network per update."""
    num_tau_prime_samples: int = _bounded(64, ge=1)
    """N': quantile samples of the target network per update."""
    num_quantile_samples: int = _bounded(32, ge=1)
    """K: quantile samples for choosing actions (mean over them)."""
    quantile_embedding_dim: int = _bounded(64, ge=1)
    """Cosine features of a quantile fraction."""
    kappa: float = _bounded(1.0, gt=0.0)
    """Huber threshold of the quantile loss."""
    n_step: int = _bounded(3, ge=1)
    """Steps summed in the return target."""
    gamma: float = _bounded(0.99, ge=0.0, le=1.0)
    """Discount factor."""
    lr: float = _bounded(5e-5, gt=0.0)
    """Adam learning rate."""
    adam_eps: float = _bounded(3.125e-4, gt=0.0)
    """Adam epsilon."""
    batch_size: int = _bounded(32, ge=1)
    """Transitions per update, from one game's buffer."""
    update_period: int = _bounded(4, ge=1)
    """Environment steps per update."""
    target_update_period: int = _bounded(8000, ge=1)
    """Environment steps between target network copies."""
    min_replay: int = _bounded(20_000, ge=1)
    """Environment steps (per policy) before the first update."""
    epsilon_start: float = _bounded(1.0, ge=0.0, le=1.0)
    """Training epsilon at the start (epsilon-greedy)."""
    epsilon_end: float = _bounded(0.01, ge=0.0, le=1.0)
    """Training epsilon after the decay."""
    epsilon_decay_steps: int = _bounded(250_000, ge=1)
    """Environment steps (after min_replay) over which epsilon falls linearly."""
    epsilon_eval: float = _bounded(0.001, ge=0.0, le=1.0)
    """Epsilon of evaluation (E-step) episodes."""
    reward_clip: float | None = _bounded(1.0, gt=0.0)
    """Training rewards are clipped to +-this (null: raw); reported returns are always raw."""
    buffer_capacity: int = _bounded(300_000, ge=2)
    """Replay capacity in transitions per (policy, game) (paper A.4: 3e5)."""
    width: float = _bounded(1.0, gt=0.0)
    """Scales every channel count and hidden width (to match parameter counts across strategies)."""
    torch_threads: int = _bounded(1, ge=1)
    """torch threads per learner or evaluator process."""


ALGORITHM_CONFIGS: dict[str, type] = {"tabular_q": TabularQConfig, "td3": TD3Config,
                                      "multihead_td3": MultiHeadTD3Config, "pcgrad_td3": PCGradTD3Config,
                                      "iqn": IQNConfig}
AlgorithmConfig = Union[TabularQConfig, TD3Config, MultiHeadTD3Config, PCGradTD3Config, IQNConfig]

# ---------------------------------------------------------------- EM, runtime, observe

Strategy = Literal["em", "single", "per_task", "random_fixed"]


@dataclass
class EMConfig:
    """The E/M loop."""

    strategy: Strategy = "em"
    """em: reassign every E-step; single (SP): one policy, all tasks; per_task (PPT): one policy per task; random_fixed: one random partition drawn at start."""
    n_policies: int | Literal["auto"] = _bounded(4, ge=1)
    """Number of policies for em and random_fixed (single uses 1, per_task one per task); auto (em only, beyond the paper): start with max_policies and let the loop retire the ones it does not need (em/auto_n.py)."""
    max_policies: int = _bounded(8, ge=1)
    """With n_policies auto: the policies the run starts with."""
    auto_tolerance: float = _bounded(0.05, ge=0.0)
    """With n_policies auto: a task's candidates are the live policies within this fraction of |best return| of its best; it goes to the candidate the plain argmax gives the most tasks."""
    retire_after: int | None = _bounded(None, ge=1)
    """With n_policies auto: a live policy that holds no task at this many consecutive E-steps retires (no more M-steps or evaluation); unset: min(5, max(1, iterations // 20))."""
    retire_warmup: int | None = _bounded(None, ge=0)
    """With n_policies auto: no policy retires and no merge trial starts during the first this many E-steps (untrained policies' scores are noise); unset: min(10, iterations // 10)."""
    merge_trial: int | None = _bounded(None, ge=0)
    """With n_policies auto: E-steps a merge trial suspends the smallest cluster's policy for, to see whether the other policies can hold its tasks (em/auto_n.py); 0: no trials; unset: min(10, max(1, iterations // 20))."""
    steps_per_m_step: int = _bounded(500, ge=1)
    """T_M: environment steps each policy trains per M-step (whole episodes; the last one is finished)."""
    eval_episodes: int = _bounded(3, ge=1)
    """Greedy episodes per (policy, task) pair in the E-step."""
    eval_steps: int | None = _bounded(None, ge=1)
    """If set, each pair runs whole episodes until this many steps instead (Atari: 27,000), and scores their mean return."""
    iterations: int = _bounded(200, ge=1)
    """Number of E/M iterations; a final E-step follows the last M-step."""
    task_sampling: Literal["uniform", "least_transitions"] = "uniform"
    """M-step task choice per episode: uniform over the assigned tasks, or the assigned task with the fewest steps so far in this M-step."""
    assignment: Literal["hard", "soft"] = "hard"
    """hard: each policy trains on the tasks it wins (the paper); soft: each policy samples every task in proportion to the task's weight on it, a softmax over policies of the task's normalised E-step returns (em/soft.py); the argmax stays the reported assignment. em only, with task_sampling uniform."""
    soft_temperature: float = _bounded(0.1, gt=0.0)
    """The soft weights' temperature on returns normalised to [0, 1] per task: small approaches the hard argmax, large an even spread."""
    e_step: Literal["full", "racing"] = "full"
    """full: every pair plays the whole budget (the paper); racing: per task the candidates play rounds and a policy confidently below the task's leader leaves its race (em/racing.py); em only."""
    racing_confidence: float = _bounded(0.95, gt=0.5, lt=1.0)
    """With e_step racing: the one-sided confidence of the paired t-test and the sign test that both must pass to drop a policy from a task's race, over all its rounds (each round tests at 1 - (1 - racing_confidence) / (rounds - 1))."""
    racing_margin: float = _bounded(0.01, ge=0.0, lt=1.0)
    """With e_step racing: a policy leaves a task's race only when confidently below the leader by more than this share of the leader's |mean return| (near-ties play the whole budget)."""
    racing_round: int = _bounded(2, ge=1)
    """With e_step racing and eval_episodes: episodes per pair per round; the elimination tests run after each (em/racing.py)."""
    racing_share: float = _bounded(0.125, gt=0.0, le=1.0)
    """With e_step racing and eval_steps: the share of the step budget each round adds per pair."""


@dataclass
class ReplayConfig:
    """Where a replay-based algorithm's buffers live (ignored by online algorithms such as tabular_q)."""

    actor: bool = True
    """One replay-buffer actor per policy; false keeps each buffer inside its learner's process."""
    chunk: int = _bounded(128, ge=1)
    """Transitions the learner sends to its replay actor per call."""
    prefetch: int = _bounded(32, ge=1)
    """Batches fetched per sample call; the next call is in flight while these train."""
    persist: bool = False
    """Write every transition to the run directory (replay/policy_NNN/, Arrow IPC segments, in the background) so that a resume or a restarted replay actor gets the buffer back exactly; needs replay.actor."""
    segment_rows: int = _bounded(50_000, ge=1)
    """Transitions per segment file when persisting."""


@dataclass
class RuntimeConfig:
    """Where and how the workers run."""

    address: str | None = None
    """Ray cluster to join ("auto", "host:6379", "ray://..."); null starts a local instance."""
    num_cpus: int | None = _bounded(None, ge=1)
    """CPUs of the local instance; null means all of this machine's. Not allowed with address."""
    evaluators: int = _bounded(2, ge=1)
    """Number of evaluator actors."""
    learner_cpus: float | None = _bounded(None, gt=0.0)
    """Logical CPUs per learner actor; null shares the cluster's CPUs among all actors."""
    evaluator_cpus: float | None = _bounded(None, gt=0.0)
    """Logical CPUs per evaluator actor; null shares the cluster's CPUs among all actors."""
    learner_gpus: float = _bounded(0.0, ge=0.0)
    """GPUs per learner actor (fractions share a GPU); > 0 runs the learner's torch on CUDA."""
    evaluator_gpus: float = _bounded(0.0, ge=0.0)
    """GPUs per evaluator actor (fractions share a GPU); > 0 runs its acting forward passes on CUDA."""
    envs_per_actor: int | None = _bounded(None, ge=1)
    """Environments an evaluator steps at once, with one forward pass per step for all of them; null: the task set's default (chain and corner grid 16, pendulum 140, Atari and the walkers 8). 1 plays one environment at a time."""
    train_envs_per_actor: int = _bounded(1, ge=1)
    """Environments a learner that plays its own episodes, or a collector, steps at once (one forward pass per step for all); the updates per env step stay the algorithm's. 1, the default, plays the paper's one environment at a time. With several, a frame replay (iqn) holds each environment's episode back until it ends, then stores it whole."""
    inference_dtype: Literal["float32", "bfloat16", "float16"] = "float32"
    """Precision of acting forward passes (evaluators, collectors, learners playing), never of learning: bfloat16 on a CPU (fast with AMX or AVX-512 BF16; slower without; iqn acts with a copy of its network cast once per weight change, td3 autocasts), float16 needs the acting actors on CUDA. torch algorithms only."""
    collectors: int = _bounded(0, ge=0)
    """Collector actors per policy (replay-based algorithms with replay.actor): they play the M-step's episodes with the latest weights and feed the policy's replay actor while its learner only trains; 0 has the learner play them itself."""
    collector_cpus: float | None = _bounded(None, gt=0.0)
    """Logical CPUs per collector actor; null shares the cluster's CPUs among all actors."""
    collector_gpus: float = _bounded(0.0, ge=0.0)
    """GPUs per collector actor (fractions share a GPU); > 0 runs its acting forward passes on CUDA."""
    collector_sync_steps: int = _bounded(1000, ge=1)
    """Env steps a collector plays per round; each round starts with the learner's newest weights."""
    include_dashboard: bool = False
    """Start the Ray dashboard with a local instance (bound to 127.0.0.1)."""
    start_timeout_s: float | None = _bounded(None, gt=0.0)
    """Seconds the run's actors (and any replacement) may take to be placed and started; past it the run stops naming the actors and resources that could not be placed. null: 300 on a local instance, 1800 when joining a cluster (an autoscaler may be adding nodes)."""


@dataclass
class FaultsConfig:
    """What the run survives and what stops it (docs/fault-tolerance.md)."""

    max_failures: int = _bounded(3, ge=0)
    """Actor failures survived per run (a dead or hung evaluator, a dead learner or replay actor); one more stops the run, last checkpoint intact."""
    eval_timeout_s: float | None = _bounded(1800.0, gt=0.0)
    """Seconds an evaluator may spend on one work item (a policy on a few tasks) before it counts as hung, is replaced and its work rescheduled; null waits forever."""
    on_nonfinite: Literal["stop", "skip"] = "stop"
    """A NaN or inf reward, observation or loss: stop the run naming policy, task and step, or skip it (the episode ends there, the update is dropped) and count it."""


@dataclass
class ObserveConfig:
    """What the run writes to its directory."""

    tensorboard: bool = True
    """Write TensorBoard events under tb/."""
    checkpoint_every: int = _bounded(1, ge=1)
    """Save a checkpoint every this many iterations (and always after the last)."""
    keep_checkpoints: int = _bounded(0, ge=0)
    """Keep the newest this many checkpoints; 0 keeps all."""
    progress_interval_s: float = _bounded(5.0, ge=0.0)
    """Seconds between progress lines when the console is not a terminal."""
    plot_every: int = _bounded(100, ge=0)
    """Draw the learning curve and the assignment picture (as `emcluster plot`) into TensorBoard every this many E-steps, and at the last; 0 never."""


@dataclass
class Config:
    """A whole run."""

    name: str = "run"
    """Run name; the default run directory is runs/<name>-<timestamp>."""
    seed: int = _bounded(0, ge=0)
    """Root seed: every worker's stream is derived from it."""
    tasks: TaskConfig = field(default_factory=CornerGridTasks)
    algorithm: AlgorithmConfig = field(default_factory=TabularQConfig)
    em: EMConfig = field(default_factory=EMConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    faults: FaultsConfig = field(default_factory=FaultsConfig)
    observe: ObserveConfig = field(default_factory=ObserveConfig)


SECTIONS: dict[str, type] = {"em": EMConfig, "replay": ReplayConfig, "runtime": RuntimeConfig,
                             "faults": FaultsConfig, "observe": ObserveConfig}
KINDED: dict[str, dict[str, type]] = {"tasks": TASK_CONFIGS, "algorithm": ALGORITHM_CONFIGS}
DEFAULT_KINDS = {"tasks": "corner_grid", "algorithm": "tabular_q"}


# ---------------------------------------------------------------- building and checking


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in typing.get_args(tp))
    if origin in (Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is list:
        return f"list of {_type_name(typing.get_args(tp)[0])}"
    if tp is type(None):
        return "null"
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp: Any, path: str) -> Any:
    """Check `value` against the type hint `tp`; return it (ints widened to float where a float is asked)."""
    origin = typing.get_origin(tp)
    bad = ConfigError(f"{path}: expected {_type_name(tp)}, got {value!r}")
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(f"{path}: must be one of {_type_name(tp)}, got {value!r}")
        return value
    if origin in (Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, path)
            except ConfigError:
                continue
        raise bad
    if origin is list:
        if not isinstance(value, list):
            raise bad
        (item,) = typing.get_args(tp)
        return [_coerce(v, item, f"{path}[{i}]") for i, v in enumerate(value)]
    if tp is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return value
    if tp is float:
        # YAML 1.1 reads "1e-6" as a string; accept any string that is a plain number.
        if isinstance(value, str):
            try:
                value = float(value)
            except ValueError:
                raise bad from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        if not math.isfinite(value):
            raise ConfigError(f"{path}: must be a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise bad
        return value
    raise ConfigError(f"{path}: unsupported field type {tp!r}")  # a programming error in this module


def _check_bounds(value: Any, meta: Any, path: str) -> None:
    if value is None or not meta:
        return
    values = value if isinstance(value, list) else [value]
    for v in values:
        if isinstance(v, str):         # a literal beside a number (em.n_policies: auto)
            continue
        if "ge" in meta and v < meta["ge"]:
            raise ConfigError(f"{path}: must be >= {meta['ge']}, got {value!r}")
        if "gt" in meta and v <= meta["gt"]:
            raise ConfigError(f"{path}: must be > {meta['gt']}, got {value!r}")
        if "le" in meta and v > meta["le"]:
            raise ConfigError(f"{path}: must be <= {meta['le']}, got {value!r}")
        if "lt" in meta and v >= meta["lt"]:
            raise ConfigError(f"{path}: must be < {meta['lt']}, got {value!r}")


def _build(cls: type, data: Any, path: str) -> Any:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{path}.{unknown[0]}: unknown key (known: {', '.join(fields)})")
    kwargs = {}
    for name, f in fields.items():
        if name not in data:
            continue
        value = _coerce(data[name], hints[name], f"{path}.{name}")
        _check_bounds(value, f.metadata, f"{path}.{name}")
        kwargs[name] = value
    return cls(**kwargs)


def _build_kinded(section: str, data: Any) -> Any:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{section}: expected a mapping, got {data!r}")
    registry = KINDED[section]
    kind = data.get("kind", DEFAULT_KINDS[section])
    if kind not in registry:
        raise ConfigError(f"{section}.kind: unknown {section} kind {kind!r} (known: {', '.join(registry)})")
    return _build(registry[kind], {**data, "kind": kind}, section)


def _check_combinations(cfg: Config) -> None:
    t = cfg.tasks
    if isinstance(t, ChainTasks):
        start = t.length // 2 if t.start is None else t.start
        if not 0 < start < t.length - 1:
            raise ConfigError(f"tasks.start: must lie strictly between the goals 0 and {t.length - 1}, got {start}")
        if not t.reward_periods:
            raise ConfigError("tasks.reward_periods: needs at least one schedule")
    elif isinstance(t, CornerGridTasks):
        cells = ([] if t.start is None else [("tasks.start", t.start)]) + [
            (f"tasks.goals[{i}]", g) for i, g in enumerate(t.goals)]
        for path, cell in cells:
            if len(cell) != 2:
                raise ConfigError(f"{path}: a cell is [x, y], got {cell!r}")
            if not all(0 <= c < t.size for c in cell):
                raise ConfigError(f"{path}: {cell!r} lies outside the {t.size}x{t.size} grid")
        if not t.goals:
            raise ConfigError("tasks.goals: needs at least one goal")
        start = [t.size // 2, t.size // 2] if t.start is None else t.start
        seen: dict[tuple[int, int], int] = {}
        for i, g in enumerate(t.goals):
            if g == start:
                raise ConfigError(f"tasks.goals[{i}]: {g!r} is the start cell")
            if tuple(g) in seen:
                raise ConfigError(f"tasks.goals[{i}]: {g!r} repeats tasks.goals[{seen[tuple(g)]}]")
            seen[tuple(g)] = i
    elif isinstance(t, PendulumTasks):
        if not t.lengths:
            raise ConfigError("tasks.lengths: needs at least one length")
    elif isinstance(t, AtariTasks):
        if not t.games:
            raise ConfigError("tasks.games: needs at least one game")
        if len(set(t.games)) != len(t.games):
            raise ConfigError(f"tasks.games: a game is listed twice in {t.games}")
    if isinstance(t, BipedalTrackTasks):
        if not t.tasks:
            raise ConfigError("tasks.tasks: needs at least one event")
        unknown = [e for e in t.tasks if e not in _TRACK_EVENTS]
        if unknown:
            raise ConfigError(f"tasks.tasks: unknown event {unknown[0]!r} (known: {', '.join(_TRACK_EVENTS)})")
        if len(set(t.tasks)) != len(t.tasks):
            raise ConfigError(f"tasks.tasks: an event is listed twice in {t.tasks}")
    if isinstance(t, BipedalLegsTasks):
        if not t.leg_lengths or not t.obstacle_spacings:
            raise ConfigError("tasks.leg_lengths, tasks.obstacle_spacings: each needs at least one value")
    if cfg.em.n_policies == "auto" and cfg.em.strategy != "em":
        raise ConfigError(f"em.n_policies: auto is for strategy em, not {cfg.em.strategy}")
    if cfg.em.assignment == "soft" and cfg.em.strategy != "em":
        raise ConfigError(f"em.assignment: soft assignments are for strategy em, not {cfg.em.strategy}")
    if cfg.em.e_step == "racing" and cfg.em.strategy != "em":
        raise ConfigError(f"em.e_step: racing decides assignments, and strategy {cfg.em.strategy} does not use them; "
                          "use it with strategy em")
    if cfg.em.assignment == "soft" and cfg.em.task_sampling != "uniform":
        raise ConfigError("em.assignment: soft samples each episode's task by its weights; set em.task_sampling: uniform")
    a = cfg.algorithm
    if isinstance(a, MultiHeadTD3Config) and len(a.hidden) < 2:
        raise ConfigError(f"algorithm.hidden: multihead_td3 needs at least two hidden layers (a per-task one and a shared one), got {a.hidden}")
    if isinstance(a, PCGradTD3Config) and not a.hidden:
        raise ConfigError("algorithm.hidden: pcgrad_td3 needs at least one shared hidden layer")
    if cfg.replay.persist and not cfg.replay.actor:
        raise ConfigError("replay.persist: needs replay.actor (the replay actor writes the segments)")
    if cfg.replay.persist and isinstance(a, IQNConfig):
        raise ConfigError("replay.persist: not available for iqn's frame replay yet")
    if isinstance(a, IQNConfig) and a.epsilon_end > a.epsilon_start:
        raise ConfigError(f"algorithm.epsilon_end: {a.epsilon_end} is above epsilon_start {a.epsilon_start}")
    r = cfg.runtime
    if r.learner_gpus > 0 and isinstance(a, TabularQConfig):
        raise ConfigError("runtime.learner_gpus: tabular_q runs on the CPU; set it to 0")
    if r.collectors and not (cfg.replay.actor and not isinstance(a, TabularQConfig)):
        raise ConfigError("runtime.collectors: collectors feed a replay actor; they need a replay-based algorithm "
                          "and replay.actor")
    if r.collector_gpus > 0 and not r.collectors:
        raise ConfigError("runtime.collector_gpus: set runtime.collectors too")
    if isinstance(a, TabularQConfig):
        if r.evaluator_gpus > 0:
            raise ConfigError("runtime.evaluator_gpus: tabular_q runs on the CPU; set it to 0")
        if r.inference_dtype != "float32":
            raise ConfigError(f"runtime.inference_dtype: tabular_q has no precision to choose; {r.inference_dtype} "
                              "is for torch algorithms")
    if r.inference_dtype == "float16":
        players = [("evaluator_gpus", r.evaluator_gpus),
                   ("collector_gpus", r.collector_gpus) if r.collectors else ("learner_gpus", r.learner_gpus)]
        cpu = [key for key, gpus in players if gpus <= 0]
        if cpu:
            raise ConfigError(f"runtime.inference_dtype: float16 acting needs CUDA, but runtime.{cpu[0]} is 0 "
                              "(bfloat16 is the CPU's reduced precision)")
    for key in ("learner_gpus", "evaluator_gpus", "collector_gpus"):
        gpus = getattr(r, key)
        if gpus > 1 and gpus != int(gpus):
            raise ConfigError(f"runtime.{key}: above 1 it must be a whole number (Ray's rule), got {gpus}")
    if r.address is not None and r.num_cpus is not None:
        raise ConfigError("runtime.num_cpus: sets the CPUs of a local instance; a cluster given by runtime.address has its own")


def from_dict(data: Any) -> Config:
    """Build and check a Config from a plain mapping (as read from YAML)."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"config: expected a mapping at the top level, got {type(data).__name__}")
    known = {f.name for f in dataclasses.fields(Config)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown key (known: {', '.join(sorted(known))})")
    hints = typing.get_type_hints(Config)
    kwargs: dict[str, Any] = {}
    for name in ("name", "seed"):
        if name in data:
            kwargs[name] = _coerce(data[name], hints[name], name)
            _check_bounds(kwargs[name], Config.__dataclass_fields__[name].metadata, name)
    for name in KINDED:
        kwargs[name] = _build_kinded(name, data.get(name))
    for name, cls in SECTIONS.items():
        kwargs[name] = _build(cls, data.get(name), name)
    cfg = Config(**kwargs)
    _check_combinations(cfg)
    return cfg


def to_dict(cfg: Any) -> Any:
    """The resolved config as plain data (what is saved as config.yaml)."""
    return dataclasses.asdict(cfg)


def parse_override(item: str) -> tuple[list[str], Any]:
    """`section.key=value` -> (["section", "key"], value), the value parsed as YAML."""
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. em.n_policies=4")
    key, _, raw = item.partition("=")
    parts = [p for p in key.strip().split(".")]
    if not all(parts) or len(parts) > 2:
        raise ConfigError(f"--set {item!r}: KEY is 'name', 'seed' or 'section.key'")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as e:
        raise ConfigError(f"--set {key}: value is not valid YAML ({str(e).splitlines()[0]})") from None
    return parts, value


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Apply `--set` items to a raw mapping (a copy is returned)."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    for item in overrides:
        parts, value = parse_override(item)
        if len(parts) == 1:
            out[parts[0]] = value
            continue
        section, key = parts
        current = out.get(section)
        if current is None:
            current = {}
        if not isinstance(current, dict):
            raise ConfigError(f"--set {section}.{key}: {section} is not a section")
        current = dict(current)
        if section in KINDED and key == "kind" and current.get("kind", DEFAULT_KINDS[section]) != value:
            # A new kind starts from that kind's defaults: the old kind's keys may not exist there.
            current = {}
        current[key] = value
        out[section] = current
    return out


BUILTIN_CONFIGS = Path(__file__).resolve().parent / "configs"
"""The shipped configs (package data; `configs/` at the top of the repository links here)."""


def builtin_configs() -> list[str]:
    """Names of the shipped configs (`corner_grid`, `atari12`, ...)."""
    return sorted(p.stem for p in BUILTIN_CONFIGS.glob("*.yaml"))


def resolve_config(path: str | Path) -> Path:
    """A config file: `path` where it exists, else the shipped config it names, from any directory:
    `corner_grid`, `corner_grid.yaml` or `configs/corner_grid.yaml`."""
    p = Path(path)
    if p.is_file():
        return p
    name = p.name.removesuffix(".yaml").removesuffix(".yml")
    if str(p.parent) in (".", "configs") and (BUILTIN_CONFIGS / f"{name}.yaml").is_file():
        return BUILTIN_CONFIGS / f"{name}.yaml"
    raise ConfigError(f"{p}: no such config file, and no shipped config of that name "
                      f"(shipped: {', '.join(builtin_configs())})")


def read_yaml(path: str | Path) -> dict:
    """Read a config file's raw mapping (a path, or the name of a shipped config: resolve_config)."""
    p = resolve_config(path)
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as e:
        raise ConfigError(f"{p}: not valid YAML ({str(e).splitlines()[0]})") from None
    return {} if data is None else data


def load(path: str | Path | None, overrides: list[str] = ()) -> Config:
    """Load a config file (or the defaults, for None), apply `--set` overrides and check the result."""
    data = read_yaml(path) if path is not None else {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return from_dict(apply_overrides(data, list(overrides)))
