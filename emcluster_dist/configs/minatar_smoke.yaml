# MinAtar in miniature, for 2 cores in a couple of minutes (CI runs it on Ray): all five games, the
# minatar config's IQN (MinAtar-scale network, a head and a frame replay per game) with 8 quantile
# samples, first update after 500 steps, n = 2 policies, T_M = 1,000 steps, 200 evaluation steps per
# pair, episodes cut at 500 steps; one collector actor per policy plays while its learner trains.
# It shows the machinery, not learning.
name: minatar_smoke
seed: 0
tasks:
  kind: minatar
  games: [asterix, breakout, freeway, seaquest, space_invaders]
  max_episode_steps: 500
algorithm:
  kind: iqn
  torso: minatar
  num_tau_samples: 8
  num_tau_prime_samples: 8
  num_quantile_samples: 8
  lr: 1.0e-4
  min_replay: 500
  epsilon_decay_steps: 4000
  target_update_period: 500
  buffer_capacity: 5000
  reward_clip: null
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
