# The paper's Atari job (A.4) for a Ray cluster with GPUs: the 12 games with sticky actions 0.25,
# IQN with Dopamine's defaults (N = N' = 64, K = 32, n-step 3, lr 5e-5, target copy every 8,000
# steps, an update every 4 steps after 20,000, epsilon 1 -> 0.01 over 250k steps, eval epsilon
# 0.001), a head and a 3e5-transition replay per (policy, game), n = 4 policies, T_M = 250,000
# steps per policy, each (policy, game) pair evaluated for 27,000 steps, the game with the fewest
# transitions trained next (A.4). Every replay full: 4 x 12 x 3e5 x 7 KB = 102 GB across the
# learners' nodes (about 25 GB per learner); the run refuses to start where a learner's share
# does not fit a node. Learners take a quarter GPU each and only train: 4 collector actors per
# policy (a CPU each) play the episodes with weights pulled every 1,000 steps and feed the
# policy's replay actor. Evaluators take a CPU each; collectors and evaluators spread over nodes.
name: atari12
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
em:
  strategy: em
  n_policies: 4
  steps_per_m_step: 250000
  eval_steps: 27000
  iterations: 200
  task_sampling: least_transitions
observe:
  keep_checkpoints: 3        # each holds 4 policies x (online + target + Adam) = about 130 MB
runtime:
  evaluators: 24
  learner_gpus: 0.25
  learner_cpus: 2
  evaluator_cpus: 1
  collectors: 4
  collector_cpus: 1
  collector_sync_steps: 1000
replay:
  # the replay on disk (replay.persist, on by default): a frame replay holds the log rows not yet in a
  # segment in memory, two frames each and their copy on the way to disk: 4 x 10,000 x 7,056 bytes =
  # 282 MB per replay actor at this size (50,000 rows, the default, would be 1.4 GB)
  segment_rows: 10000
