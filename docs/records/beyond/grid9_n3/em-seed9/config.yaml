name: corner_grid9
seed: 9
tasks:
  kind: corner_grid
  size: 9
  start:
  - 4
  - 4
  goals:
  - - 0
    - 0
  - - 1
    - 0
  - - 0
    - 1
  - - 0
    - 8
  - - 1
    - 8
  - - 0
    - 7
  - - 8
    - 8
  - - 7
    - 8
  - - 8
    - 7
  goal_reward: 10.0
  train_max_steps: 50
  eval_max_steps: 9
algorithm:
  kind: tabular_q
  alpha: 0.2
  gamma: 0.9
  epsilon0: 0.2
  epsilon_decay: 1.0e-06
  bootstrap_truncated: false
em:
  strategy: em
  n_policies: 3
  max_policies: 8
  auto_tolerance: 0.05
  retire_after: null
  retire_warmup: null
  merge_trial: null
  split_gain: 0.25
  split_trial: null
  grow_warmup: null
  steps_per_m_step: 500
  eval_episodes: 3
  eval_steps: null
  held_out_episodes: null
  iterations: 200
  task_sampling: uniform
  assignment: hard
  soft_temperature: 0.1
  e_step: full
  racing_confidence: 0.95
  racing_margin: 0.01
  racing_round: 2
  racing_share: 0.125
  schedule: sync
replay:
  actor: true
  chunk: 128
  prefetch: 32
  persist: false
  segment_rows: 50000
runtime:
  address: null
  num_cpus: null
  memory_gib: null
  evaluators: 2
  learner_cpus: 0.4
  evaluator_cpus: 0.4
  learner_gpus: 0.0
  evaluator_gpus: 0.0
  envs_per_actor: null
  eval_batch: fixed
  train_envs_per_actor: 1
  inference_dtype: auto
  collectors: 0
  collector_cpus: 0.4
  collector_gpus: 0.0
  collector_sync_steps: 1000
  collector_order: fixed
  include_dashboard: false
  start_timeout_s: null
faults:
  max_failures: 3
  eval_timeout_s: 1800.0
  m_step_stall_s: 600.0
  on_nonfinite: stop
observe:
  tensorboard: true
  checkpoint_every: 1
  keep_checkpoints: 0
  progress_interval_s: 5.0
  plot_every: 100
  wandb:
    mode: 'off'
    project: emcluster_dist
    entity: null
  callbacks: []
