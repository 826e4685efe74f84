# The paper's multi-head baseline for the Atari job (A.4, Figure 6): configs/atari12.yaml with one
# policy, a head and a replay ring per game around one shared body (em.strategy single), the game
# with the fewest transitions trained next, as EM's policies. Paper A.4 gives every approach the
# same number of tunable parameters: EM's 4 policies hold 7,867,880, so the one network's layers
# are scaled by algorithm.width 2.08 (67, 133, 133 channels, 1,065 hidden): 7,848,701 (-0.24%;
# `emcluster tasks atari12_multihead` prints it). The same total frames and E-steps as EM: 200
# iterations of T_M = 1,000,000 steps (4 x 250,000). The same hardware as EM: the whole GPU for
# the one learner, 16 collectors. Every replay full: 12 x 3e5 x 7 KB = 25 GB on the learner's node.
name: atari12_multihead
seed: 0
tasks:
  kind: atari
  games: [Alien, Assault, BankHeist, ChopperCommand, DemonAttack, Jamesbond, MsPacman, Phoenix,
          Riverraid, SpaceInvaders, WizardOfWor, Zaxxon]
  sticky_actions: 0.25
  frame_skip: 4
  screen_size: 84
  frame_stack: 4
  max_episode_steps: 27000
algorithm:
  kind: iqn
  num_tau_samples: 64
  num_tau_prime_samples: 64
  num_quantile_samples: 32
  kappa: 1.0
  n_step: 3
  gamma: 0.99
  lr: 5.0e-5
  adam_eps: 3.125e-4
  batch_size: 32
  update_period: 4
  target_update_period: 8000
  min_replay: 20000
  epsilon_start: 1.0
  epsilon_end: 0.01
  epsilon_decay_steps: 250000
  epsilon_eval: 0.001
  reward_clip: 1.0
  buffer_capacity: 300000
  width: 2.08
em:
  strategy: single
  steps_per_m_step: 1000000
  eval_steps: 27000
  iterations: 200
  task_sampling: least_transitions
observe:
  keep_checkpoints: 3
runtime:
  evaluators: 24
  learner_gpus: 1.0
  learner_cpus: 2
  evaluator_cpus: 1
  collectors: 16
  collector_cpus: 1
  collector_sync_steps: 1000
replay:
  # the replay on disk (replay.persist, on by default): a frame replay holds the log rows not yet in a
  # segment in memory, two frames each and their copy on the way to disk: 4 x 10,000 x 7,056 bytes =
  # 282 MB per replay actor at this size (50,000 rows, the default, would be 1.4 GB)
  segment_rows: 10000
