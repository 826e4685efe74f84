name: minatar
seed: 1
tasks:
  kind: minatar
  games:
  - asterix
  - breakout
  - freeway
  - space_invaders
  sticky_actions: 0.1
  difficulty_ramping: true
  max_episode_steps: 10000
algorithm:
  kind: iqn
  num_tau_samples: 8
  num_tau_prime_samples: 8
  num_quantile_samples: 16
  quantile_embedding_dim: 64
  kappa: 1.0
  n_step: 3
  gamma: 0.99
  lr: 0.0001
  adam_eps: 0.0003125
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
  width: 1.0
  torch_threads: 1
  torso: minatar
em:
  strategy: per_task
  n_policies: 2
  max_policies: 8
  auto_tolerance: 0.05
  retire_after: null
  retire_warmup: null
  merge_trial: null
  steps_per_m_step: 50000
  eval_episodes: 3
  eval_steps: 2000
  iterations: 5
  task_sampling: least_transitions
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
  persist: true
  segment_rows: 50000
runtime:
  address: null
  num_cpus: null
  memory_gib: null
  evaluators: 1
  learner_cpus: 0.2222
  evaluator_cpus: 0.2222
  learner_gpus: 0.0
  evaluator_gpus: 0.0
  envs_per_actor: null
  eval_batch: fixed
  train_envs_per_actor: 1
  inference_dtype: auto
  collectors: 0
  collector_cpus: 0.2222
  collector_gpus: 0.0
  collector_sync_steps: 1000
  collector_order: arrival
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
  plot_every: 10
  wandb:
    mode: 'off'
    project: emcluster_dist
    entity: null
