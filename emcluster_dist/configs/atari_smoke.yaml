# The Atari job in miniature, for 2 cores in about 90 s (CI runs it): 2 of the paper's games,
# IQN at half width with 8 quantile samples (a full-size IQN update takes about 0.4 s on one CPU
# core; docs/results.md), first update after 500 steps, epsilon decay over 4,000, target copy
# every 500, n = 2 policies, T_M = 1,000 steps, 200 evaluation steps per pair, episodes cut at
# 300 steps; one collector actor per policy plays while its learner trains (the atari12 layout).
# It shows the machinery, not learning.
name: atari_smoke
seed: 0
tasks:
  kind: atari
  games: [SpaceInvaders, DemonAttack]
  max_episode_steps: 300
algorithm:
  kind: iqn
  batch_size: 32
  num_tau_samples: 8
  num_tau_prime_samples: 8
  num_quantile_samples: 8
  width: 0.5
  min_replay: 500
  epsilon_decay_steps: 4000
  target_update_period: 500
  buffer_capacity: 5000
em:
  strategy: em
  n_policies: 2
  steps_per_m_step: 1000
  eval_steps: 200
  iterations: 2
  task_sampling: least_transitions
runtime:
  evaluators: 1
  collectors: 1
  collector_sync_steps: 250
replay:
  # the replay on disk (replay.persist, on by default): a frame replay holds the log rows not yet in a
  # segment in memory, two frames each and their copy on the way to disk: 4 x 10,000 x 7,056 bytes =
  # 282 MB per replay actor at this size (50,000 rows, the default, would be 1.4 GB)
  segment_rows: 10000
