# MinAtar's five games with IQN at the MinAtar paper's network scale (one 16-channel 3x3
# convolution and a 128-unit layer), a head and a frame replay per game, for learning runs on a
# small machine (make results-minatar). Hyperparameters against the MinAtar paper's DQN and
# Dopamine's IQN: docs/deviations.md; the update period and quantile counts were chosen from
# `emcluster bench minatar` (docs/results.md).
name: minatar
seed: 0
tasks:
  kind: minatar
  games: [asterix, breakout, freeway, seaquest, space_invaders]
  sticky_actions: 0.1
  max_episode_steps: 10000
algorithm:
  kind: iqn
  torso: minatar
  num_tau_samples: 8
  num_tau_prime_samples: 8
  num_quantile_samples: 16
  quantile_embedding_dim: 64
  n_step: 3
  gamma: 0.99
  lr: 1.0e-4
  adam_eps: 3.125e-4
  batch_size: 32
  update_period: 4
  target_update_period: 4000
  min_replay: 5000
  epsilon_start: 1.0
  epsilon_end: 0.05
  epsilon_decay_steps: 100000
  epsilon_eval: 0.001
  reward_clip: null
  buffer_capacity: 100000
em:
  strategy: em
  n_policies: 2
  steps_per_m_step: 50000
  eval_steps: 2000
  iterations: 80
  task_sampling: least_transitions
runtime:
  evaluators: 1
# a stopped run (make results-minatar continues it) resumes with its frame replays as they were: each
# replay actor logs to RUN_DIR/replay/ (about 12 bytes per step, zstd; docs/fault-tolerance.md)
replay:
  persist: true
observe:
  checkpoint_every: 1
  plot_every: 10
