name: atari_smoke
seed: 0
tasks:
  kind: atari
  games:
  - SpaceInvaders
  - DemonAttack
  sticky_actions: 0.25
  frame_skip: 4
  screen_size: 84
  frame_stack: 4
  max_episode_steps: 300
algorithm:
  kind: iqn
  num_tau_samples: 8
  num_tau_prime_samples: 8
  num_quantile_samples: 8
  quantile_embedding_dim: 64
  kappa: 1.0
  n_step: 3
  gamma: 0.99
  lr: 5.0e-05
  adam_eps: 0.0003125
  batch_size: 32
  update_period: 4
  target_update_period: 500
  min_replay: 500
  epsilon_start: 1.0
  epsilon_end: 0.01
  epsilon_decay_steps: 4000
  epsilon_eval: 0.001
  reward_clip: 1.0
  buffer_capacity: 5000
  width: 0.5
  torch_threads: 1
  torso: nature
em:
  strategy: em
  n_policies: 2
  max_policies: 8
  auto_tolerance: 0.05
  retire_after: null
  retire_warmup: null
  merge_trial: null
  steps_per_m_step: 1000
  eval_episodes: 3
  eval_steps: 1000
  iterations: 2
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
  persist: false
  segment_rows: 50000
runtime:
  address: null
  num_cpus: null
  memory_gib: null
  evaluators: 1
  learner_cpus: 0.1428
  evaluator_cpus: 0.1428
  learner_gpus: 0.0
  evaluator_gpus: 0.0
  envs_per_actor: null
  eval_batch: fixed
  train_envs_per_actor: 1
  inference_dtype: auto
  collectors: 1
  collector_cpus: 0.1428
  collector_gpus: 0.0
  collector_sync_steps: 250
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
  plot_every: 100
  wandb:
    mode: 'off'
    project: emcluster_dist
    entity: null
